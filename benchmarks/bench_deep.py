"""Speed of depthkey's deep EXR writer and reader against OpenImageIO (and OpenEXR's bindings).

The workload is the sample plate ``samples/studio.1001.exr`` (1920x1080): its ground-truth depth
made constant per superpixel (the median of each SLIC superpixel, as the superpixel upscaler
produces it), SLIC labels (``--segments``, default 20000) and a depth-edge threshold of 1 mm,
which gives about 2.3 M samples (about 10 % of the pixels carry two samples). All paths write
the same samples: channels R, G, B, A (half), Z, ZBack (float), id (uint), ZIPS compression.

Timed, in one process, interleaved, best of ``--repeat`` runs after one warm-up run:

* ``depthkey``: :func:`depthkey.deep.deep_samples` (sample tables from rgb / depth / labels)
  + :func:`depthkey.deep.write_deep_image` (our deep scanline writer: numba + zlib on all cores);
* ``oiiotool``: OpenImageIO's C++ path on the same two layers as flat RGBA+Z images
  (front = the front sample of every edge pixel, back = every other sample):
  ``oiiotool front.exr --deepen back.exr --deepen --deepmerge -o out.exr`` (wall clock of
  the process, reading the two flat layers included);
* ``OIIO ImageBufAlgo``: the same in-process from the flat layers already in memory
  (``deepen`` + ``deep_merge`` + ``ImageBuf.write``);
* ``OIIO DeepData per sample`` and ``OpenEXR object arrays``: the Python deep APIs (one call
  per sample / one NumPy array per pixel and channel), timed on a 32-row band through the
  middle of the frame and extrapolated to the frame by its sample count;
* reading: :func:`depthkey.deep.read_deep` against OpenImageIO's
  ``ImageInput.read_native_deep_image`` (C++), both on our file.

depthkey deflates with libdeflate when the system has it; the zlib fallback (Python's zlib
module) is timed as well.

Writes ``benchmarks/results/deep.md`` (table) and ``benchmarks/results/deep.png`` (bars).

Usage::

    .venv/bin/python benchmarks/bench_deep.py [--repeat 3] [--segments 20000] [--threshold 0.001]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

CHANNELS = ("R", "G", "B", "A", "Z", "ZBack", "id")
FORMATS = ("half", "half", "half", "half", "float", "float", "uint")
BAND = 32  # rows for the per-sample Python APIs


def load_workload(plate_path: Path, segments: int, threshold: float):
    import scipy.ndimage as ndi

    import depthkey
    from depthkey.superpixels import segment

    plate = depthkey.read_plate(plate_path)
    z = plate.ground_truth["Z"]
    labels = segment(plate.rgb, method="slic", n_segments=segments)
    n = int(labels.max()) + 1
    med = ndi.median(z, labels, index=np.arange(n)).astype(np.float32)
    depth = med[labels]
    return plate.rgb, depth, labels


def flat_layers(img):
    """Front (edge pixels' front samples) and back (all other samples) as flat (H, W, 7)."""
    H, W = img.shape
    off = img.offsets[:-1]
    cnt = img.counts.ravel()
    two = cnt == 2
    front = np.zeros((H * W, 7), np.float32)
    back = np.zeros((H * W, 7), np.float32)
    for c, name in enumerate(CHANNELS):
        v = img.channels[name].astype(np.float64 if name == "id" else np.float32)
        front[two, c] = v[off[two]]
        back[:, c] = v[off + cnt - 1]
    return front.reshape(H, W, 7), back.reshape(H, W, 7)


def write_flat(path: Path, px: np.ndarray) -> None:
    import OpenImageIO as oiio

    H, W = px.shape[:2]
    spec = oiio.ImageSpec(W, H, 7, "float")
    spec.channelnames = CHANNELS
    spec.channelformats = tuple(oiio.TypeDesc(f) for f in FORMATS)
    spec.attribute("compression", "zips")
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_image(px)
    out.close()


def band_image(img, y0: int, rows: int):
    """Counts, offsets and channel arrays of rows y0..y0+rows-1."""
    H, W = img.shape
    off = img.offsets
    a, b = int(off[y0 * W]), int(off[(y0 + rows) * W])
    counts = img.counts[y0:y0 + rows]
    local = off[y0 * W:(y0 + rows) * W + 1] - a
    return counts, local, {k: v[a:b] for k, v in img.channels.items()}


def oiio_per_sample_write(path: Path, img, y0: int, rows: int) -> tuple[float, int]:
    import OpenImageIO as oiio

    counts, off, ch = band_image(img, y0, rows)
    W = counts.shape[1]
    t = time.perf_counter()
    spec = oiio.ImageSpec(W, rows, 7, "float")
    spec.channelnames = CHANNELS
    spec.channelformats = tuple(oiio.TypeDesc(f) for f in FORMATS)
    spec.deep = True
    spec.attribute("compression", "zips")
    dd = oiio.DeepData()
    dd.init(spec)
    cnt = counts.ravel().tolist()
    vals = [ch[k].tolist() for k in CHANNELS]
    offs = off.tolist()
    for p, n in enumerate(cnt):
        dd.set_samples(p, n)
    for p, n in enumerate(cnt):
        o = offs[p]
        for s in range(n):
            for c in range(6):
                dd.set_deep_value(p, c, s, vals[c][o + s])
            dd.set_deep_value_uint(p, 6, s, vals[6][o + s])
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_deep_image(dd)
    out.close()
    return time.perf_counter() - t, int(off[-1])


def openexr_object_write(path: Path, img, y0: int, rows: int) -> tuple[float, int]:
    import OpenEXR

    counts, off, ch = band_image(img, y0, rows)
    W = counts.shape[1]
    t = time.perf_counter()
    channels = {}
    for k in CHANNELS:
        parts = np.split(ch[k], off[1:-1])
        obj = np.empty(rows * W, dtype=object)
        for i, p in enumerate(parts):
            obj[i] = p if p.size else None
        channels[k] = obj.reshape(rows, W)
    header = {"compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.deepscanline}
    OpenEXR.File(header, channels).write(str(path))
    return time.perf_counter() - t, int(off[-1])


def best(times):
    return min(times), float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plate", type=Path, default=REPO / "samples" / "studio.1001.exr")
    ap.add_argument("--segments", type=int, default=20000)
    ap.add_argument("--threshold", type=float, default=0.001, help="depth-edge threshold, metres")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    ap.add_argument("--no-python-apis", action="store_true", help="skip the per-sample Python APIs")
    args = ap.parse_args(argv)

    import OpenImageIO as oiio

    from depthkey._io import atomic_output
    from depthkey.deep import deep_samples, read_deep, write_deep_image

    load0 = os.getloadavg()
    rgb, depth, labels = load_workload(args.plate, args.segments, args.threshold)
    H, W = depth.shape
    oiiotool = Path(sys.executable).with_name("oiiotool")
    work = Path(tempfile.mkdtemp(prefix="bench_deep."))
    ours = work / "depthkey.exr"
    merged = work / "oiiotool.exr"
    merged_py = work / "oiio_py.exr"

    def depthkey_write():
        t = time.perf_counter()
        img = deep_samples(rgb, depth, labels=labels, threshold=args.threshold)
        t1 = time.perf_counter()
        write_deep_image(ours, img)
        t2 = time.perf_counter()
        return img, t1 - t, t2 - t1

    img, _, _ = depthkey_write()  # warm-up (numba kernels load from cache or compile)
    read_deep(ours)
    n_samples = img.nsamples
    n_two = int((img.counts == 2).sum())
    front, back = flat_layers(img)
    write_flat(work / "front.exr", front)
    write_flat(work / "back.exr", back)
    fbuf, bbuf = oiio.ImageBuf(str(work / "front.exr")), oiio.ImageBuf(str(work / "back.exr"))
    fbuf.read(force=True)
    bbuf.read(force=True)
    cmd = [str(oiiotool), str(work / "front.exr"), "--deepen", str(work / "back.exr"), "--deepen",
           "--deepmerge", "-o", str(merged)]
    have_oiiotool = oiiotool.exists()

    import depthkey.deep as deep_mod

    native = deep_mod._deflate_backend()
    fallback = deep_mod._Zlib()
    t_ours, t_build, t_write, t_tool, t_iba, t_read, t_oread = [], [], [], [], [], [], []
    t_zwrite, t_zread = [], []
    for _ in range(args.repeat):
        _, b, w = depthkey_write()
        t_build.append(b)
        t_write.append(w)
        t_ours.append(b + w)
        if native.name != fallback.name:  # the zlib fallback, for machines without libdeflate
            deep_mod._BACKEND = fallback
            try:
                _, b, w = depthkey_write()
                t_zwrite.append(b + w)
                t = time.perf_counter()
                read_deep(ours)
                t_zread.append(time.perf_counter() - t)
            finally:
                deep_mod._BACKEND = native
            depthkey_write()  # leave the libdeflate-written file for the reads below
        if have_oiiotool:
            t = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            t_tool.append(time.perf_counter() - t)
        t = time.perf_counter()
        m = oiio.ImageBufAlgo.deep_merge(oiio.ImageBufAlgo.deepen(fbuf), oiio.ImageBufAlgo.deepen(bbuf))
        m.write(str(merged_py))
        t_iba.append(time.perf_counter() - t)
        t = time.perf_counter()
        back_img = read_deep(ours)
        t_read.append(time.perf_counter() - t)
        t = time.perf_counter()
        inp = oiio.ImageInput.open(str(ours))
        dd = inp.read_native_deep_image()
        inp.close()
        t_oread.append(time.perf_counter() - t)

    # per-sample Python APIs on a band through the middle, extrapolated by samples
    y0 = H // 2 - BAND // 2
    per_sample = {}
    if not args.no_python_apis:
        tb, nb = oiio_per_sample_write(work / "band_oiio.exr", img, y0, BAND)
        per_sample["OIIO DeepData per sample (Python)"] = tb * n_samples / nb
        tb, nb = openexr_object_write(work / "band_openexr.exr", img, y0, BAND)
        per_sample["OpenEXR object arrays (Python)"] = tb * n_samples / nb

    # validity, same run
    spec = oiio.ImageInput.open(str(ours)).spec()
    oiio_samples = sum(dd.samples(p) for p in range(0, dd.pixels))
    flat = np.asarray(oiio.ImageBufAlgo.flatten(oiio.ImageBuf(str(ours))).get_pixels(oiio.FLOAT))[..., :3]
    flat_err = float(np.max(np.abs(flat - rgb) / np.maximum(np.abs(rgb), 1e-2)))
    same = all(np.array_equal(back_img.channels[k], img.channels[k]) for k in img.channels)
    tool_samples = read_deep(merged).nsamples if have_oiiotool else None
    sizes = {"depthkey": ours.stat().st_size, "oiiotool": merged.stat().st_size if have_oiiotool else None}
    load1 = os.getloadavg()

    ours_best, ours_med = best(t_ours)
    rows = [("depthkey deep_samples + write_deep_image", ours_best, ours_med, f"measured, {native.name}")]
    if t_zwrite:
        rows.append(("depthkey, zlib fallback", *best(t_zwrite), "measured, Python's zlib"))
    if t_tool:
        rows.append(("oiiotool --deepen x2 --deepmerge -o (C++)", *best(t_tool), "measured"))
    rows.append(("OIIO ImageBufAlgo deepen + deep_merge + write (C++ from Python)", *best(t_iba), "measured"))
    for name, t in per_sample.items():
        rows.append((name, t, t, f"extrapolated from a {BAND}-row band"))
    read_rows = [("depthkey read_deep", *best(t_read), f"measured, {native.name}")]
    if t_zread:
        read_rows.append(("depthkey read_deep, zlib fallback", *best(t_zread), "measured, Python's zlib"))
    read_rows += [
        ("OIIO ImageInput.read_native_deep_image (C++)", *best(t_oread), "measured")]

    def ratio(t):
        return t / ours_best

    lines = [
        "# Deep EXR write / read speed",
        "",
        f"Workload: `{args.plate.relative_to(REPO) if args.plate.is_relative_to(REPO) else args.plate}` "
        f"{W}x{H}, SLIC {int(labels.max()) + 1} superpixels, per-superpixel median ground-truth depth, "
        f"edge threshold {args.threshold * 1000:g} mm: **{n_samples:,} samples**, {n_two:,} two-sample "
        f"pixels ({100 * n_two / (H * W):.1f} %). Channels R, G, B, A (half), Z, ZBack (float), id (uint); ZIPS.",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores (shared; load average "
        f"{load0[0]:.1f} at start, {load1[0]:.1f} at end), Python {platform.python_version()}, "
        f"OpenImageIO {oiio.VERSION_STRING}. Best (median) of {args.repeat} interleaved runs after a warm-up.",
        "",
        "## Write one frame",
        "",
        "| path | best s | median s | x slower than depthkey | note |",
        "|---|---:|---:|---:|---|",
    ]
    for name, b_, m_, note in rows:
        lines.append(f"| {name} | {b_:.3f} | {m_:.3f} | {ratio(b_):.1f} | {note} |")
    lines += [
        "",
        f"depthkey's time splits into sample tables {min(t_build):.3f} s + file {min(t_write):.3f} s (best).",
        "",
        "## Read it back",
        "",
        "| path | best s | median s | note |",
        "|---|---:|---:|---|",
    ]
    for name, b_, m_, note in read_rows:
        lines.append(f"| {name} | {b_:.3f} | {m_:.3f} | {note} |")
    tool_ratio = (min(t_tool) / ours_best) if t_tool else None
    lines += [
        "",
        "## Checks (same run)",
        "",
        f"* OpenImageIO reads depthkey's file as deep: {spec.deep}, {oiio_samples:,} samples "
        f"(expected {n_samples:,}), channels {', '.join(spec.channelnames)}.",
        f"* OpenImageIO's flatten of it vs the plate RGB: max relative error {flat_err:.1e} (half floats).",
        f"* read_deep gives back exactly the written samples: {same}.",
        (f"* oiiotool's merged file has {tool_samples:,} samples (its deep_merge culls samples behind "
         f"opaque front samples); sizes: depthkey {sizes['depthkey'] / 1e6:.1f} MB, oiiotool "
         f"{sizes['oiiotool'] / 1e6:.1f} MB." if have_oiiotool else "* oiiotool not found: skipped."),
        "",
        "## Bar",
        "",
        (f"* write: depthkey is **{tool_ratio:.1f}x** faster than oiiotool (bar: >= 5x): "
         f"{'met' if tool_ratio >= 5 else 'NOT met'}"
         + (f"; with the zlib fallback {min(t_tool) / min(t_zwrite):.1f}x." if t_zwrite else ".")
         if tool_ratio else "* write: oiiotool missing"),
        f"* read: depthkey {min(t_read):.3f} s vs OpenImageIO {min(t_oread):.3f} s (bar: no slower): "
        f"{'met' if min(t_read) <= min(t_oread) else 'NOT met (best of runs)'}; medians "
        f"{np.median(t_read):.3f} s vs {np.median(t_oread):.3f} s.",
        "",
        "![deep write / read times](deep.png)",
        "",
    ]
    text = "\n".join(lines)
    print(text)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4), gridspec_kw={"width_ratios": [3, 1.6]})
    names = [r[0].replace(" deep_samples + write_deep_image", "").replace(" + write (C++ from Python)", " + write")
             for r in rows]
    vals = [r[1] for r in rows]
    colours = ["tab:green" if r[0].startswith("depthkey") else "tab:gray" for r in rows]
    ax1.barh(names[::-1], vals[::-1], color=colours[::-1])
    ax1.set_xscale("log")
    ax1.set_xlabel("seconds (log), one 1920x1080 deep frame")
    ax1.set_title(f"write {n_samples / 1e6:.2f} M samples")
    for y, v in enumerate(vals[::-1]):
        ax1.text(v, y, f" {v:.2f} s", va="center", fontsize=8)
    rn = ["depthkey"] + (["depthkey\n(zlib)"] if t_zread else []) + ["OIIO (C++)"]
    rv = [min(t_read)] + ([min(t_zread)] if t_zread else []) + [min(t_oread)]
    ax2.bar(rn, rv, color=["tab:green"] + (["tab:olive"] if t_zread else []) + ["tab:gray"])
    ax2.set_ylabel("seconds")
    ax2.tick_params(axis="x", labelsize=8)
    ax2.set_title("read")
    for x, v in enumerate(rv):
        ax2.text(x, v, f"{v:.2f} s", ha="center", va="bottom", fontsize=8)
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_output(args.out / "deep.png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    with atomic_output(args.out / "deep.md") as tmp:
        Path(tmp).write_text(text)
    for f in work.iterdir():
        f.unlink()
    work.rmdir()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
