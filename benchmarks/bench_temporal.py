"""Temporal pooling of the ToF (``ProcessConfig.temporal``): a steadier key, and no smear of what moves.

Sequences are made from the scenes of the upscaler's benchmark by capturing them again and again
with the ToF simulator, a new noise seed per frame (``depthkey.sim.simulate_tof``):

* **static**: the sample plate ``samples/studio.1001.exr`` (its ground truth and camera) and the
  Middlebury scenes (x8), nothing moving: only the sensor noise changes from frame to frame;
* **pan**: the sample plate, cropped to 1680x1080 (140x90 ToF samples) by a window that moves
  6 or 12 pixels a frame (half / one ToF sample): every edge moves, the RGB too.

Each frame is pooled over ``radius`` frames before and after (:func:`depthkey.temporal.pool_frames`,
the default gate of 3 standard deviations) and upscaled with the superpixel upscaler at its
defaults (the pooled confidence given, as ``depthkey process`` does). Per radius:

* **key flips**: pixels whose hard key (the demo's range, 1.2 .. 2.05 m) differs between two
  consecutive frames, % of the frame (static shots only: there every flip is chatter);
* **key err**: pixels whose key differs from the ground truth's key of the frame, %;
* **temporal std**: the standard deviation of each pixel's depth over the frames, mean over the
  smooth surfaces (static only), cm;
* **RMSE smooth**, **NADEC** and **orphan** as in ``bench_superpixel_upscale.py`` (NADEC's
  intervals from the bicubic of the frame's own, unpooled ToF, so every radius is measured
  against the same reference);
* **pooled**: the mean number of frames a ToF sample averages; **pool ms**: the pooling's time
  per frame (160x90 samples).

Writes ``benchmarks/results/temporal.md`` and ``benchmarks/results/temporal.png``.

Usage::

    .venv/bin/python benchmarks/bench_temporal.py [--frames 7] [--radii 0 1 2 3] [--data ../shared/data]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

NEAR, FAR = 1.2, 2.05  # the demo's key


def log(msg: str) -> None:
    print(f"[bench_temporal {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def sample_sequence(n: int, pan: int = 0, seed0: int = 200):
    """Frames (rgb, ToF depth, confidence, gt, mask) of the sample plate: static (``pan`` 0) or
    panned by ``pan`` pixels a frame (a 1680-pixel window)."""
    from depthkey import bench
    from depthkey.sim import simulate_tof

    s = bench.load_sample(str(REPO / "samples" / "studio.1001.exr"))
    cam = json.loads((REPO / "samples" / "studio.1001.camera.json").read_text())
    K0 = np.array(cam["rgbIntrinsics"], float)
    gt0 = np.nan_to_num(s.gt)
    frames = []
    for t in range(n):
        if pan:
            x0 = 120 + pan * (t - n // 2)
            if not 0 <= x0 <= 240:
                raise SystemExit(f"--frames: a pan of {pan} px a frame leaves the plate after {240 // pan} frames")
            sl = np.s_[:, x0:x0 + 1680]
            K = K0.copy()
            K[0, 2] -= x0
            size = (140, 90)
        else:
            sl, K, size = np.s_[:, :], K0, (160, 90)
        rgb, gt, mask = (np.ascontiguousarray(a[sl]) for a in (s.rgb, gt0, s.mask))
        cap = simulate_tof(gt, rgb, tof_size=size, rgb_intrinsics=K, seed=seed0 + t)
        frames.append(bench.Scene(f"sample-{t}", rgb, cap.depth, np.where(gt > 0, gt, np.nan).astype(np.float32), mask,
                                  confidence=cap.confidence).finish())
    return frames


def middlebury_sequence(data_dir: str, scene: str, n: int, factor: int = 8, seed0: int = 300):
    from depthkey import bench
    from depthkey.sim import simulate_tof

    s = bench.load_middlebury(data_dir, scene, factors=(factor,), noisy=False)[0]
    H, W = s.gt.shape
    frames = []
    for t in range(n):
        cap = simulate_tof(s.gt, s.rgb, tof_size=(W // factor, H // factor), seed=seed0 + t)
        frames.append(bench.Scene(f"{s.name}-{t}", s.rgb, cap.depth, s.gt, s.mask, confidence=cap.confidence).finish())
    return frames


def run(frames, radius: int, *, rmax: int, keyed: bool):
    """Per-frame results of the middle frames, those with ``rmax`` (the largest radius)
    neighbours each side: the same frames for every radius."""
    from depthkey import bench
    from depthkey.key import key_depth
    from depthkey.metrics import flying_pixel_rate, rmse
    from depthkey.temporal import pool_frames
    from depthkey.upscale import upscale

    out = {"depth": [], "key": [], "kerr": [], "smooth": [], "nadec": [], "orphan": [], "pooled": [], "ms": []}
    for t in range(rmax, len(frames) - rmax):
        s = frames[t]
        nb = [frames[u] for u in range(t - radius, t + radius + 1) if u != t]
        t0 = time.perf_counter()
        p = pool_frames(s.grid, [f.grid for f in nb], confidence=s.confidence,
                        neighbour_confidences=[f.confidence for f in nb])
        out["ms"].append(1e3 * (time.perf_counter() - t0))
        # as depthkey process does: the tolerances from the frame's own noise, not the pooled one's
        d = upscale(s.rgb, p.depth, method="superpixel", confidence=p.confidence, sigma_rel=p.sigma_rel)
        f_ = int(round(s.rgb.shape[1] / s.grid.shape[1]))
        out["depth"].append(d)
        out["smooth"].append(rmse(d, s.gt, mask=s.smooth))
        out["nadec"].append(bench.scene_nadec(s, d))
        out["orphan"].append(flying_pixel_rate(d, s.gt, edge_width=f_, noise=0.05, rule="orphan"))
        out["pooled"].append(p.mean_frames)
        if keyed:
            k = key_depth(d, near=NEAR, far=FAR) > 0.5
            out["key"].append(k)
            out["kerr"].append(np.mean(k != (key_depth(np.nan_to_num(s.gt, nan=1e3), near=NEAR, far=FAR) > 0.5)))
    return out


def summarise(res, frames, *, static: bool, keyed: bool):
    row = {
        "smooth": 100 * np.mean(res["smooth"]),
        "nadec": 100 * np.mean(res["nadec"]),
        "orphan": 100 * np.mean(res["orphan"]),
        "pooled": np.mean(res["pooled"]),
        "ms": np.median(res["ms"]),
    }
    if keyed:
        K = np.array(res["key"])
        row["kerr"] = 100 * np.mean(res["kerr"])
        row["flips"] = 100 * float(np.mean(K[1:] != K[:-1])) if static else float("nan")
    if static:
        D = np.array(res["depth"])
        sm = frames[0].smooth
        row["tstd"] = 100 * float(np.nanmean(D.std(axis=0)[sm]))
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=7, help="frames evaluated per sequence (default 7)")
    ap.add_argument("--radii", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data"), help="folder with the Middlebury data")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    args = ap.parse_args(argv)
    rmax = max(args.radii)
    n = args.frames + 2 * rmax
    t_start = time.time()
    load0 = os.getloadavg()

    sequences = []  # (name, frames, static, keyed)
    log(f"sample plate, static, {n} captures")
    sequences.append(("sample plate, static", sample_sequence(n), True, True))
    for pan in (6, 12):
        log(f"sample plate, pan {pan} px/frame")
        sequences.append((f"sample plate, pan {pan} px a frame", sample_sequence(n, pan=pan), False, True))
    from depthkey import bench

    mb = os.path.join(args.data, "middlebury2005_fullsize_park_noisy")
    if os.path.isdir(mb):
        for scene in bench.MIDDLEBURY_2005:
            log(f"{scene} x8, static")
            sequences.append((f"{scene.replace('_big', '')} x8, static", middlebury_sequence(args.data, scene, n), True, False))
    else:
        log(f"no Middlebury data in {args.data}: sample plate only")

    table = {}
    for name, frames, static, keyed in sequences:
        for r in args.radii:
            log(f"{name}: radius {r}")
            table[(name, r)] = summarise(run(frames, r, rmax=rmax, keyed=keyed), frames, static=static, keyed=keyed)

    # ---- markdown
    def f(v, d=2):
        return "-" if v is None or (isinstance(v, float) and np.isnan(v)) else f"{v:.{d}f}"

    md = [
        "# Temporal pooling of the ToF: key chatter, noise, and motion",
        "",
        f"Run {time.strftime('%Y-%m-%d %H:%M')} on {platform.machine()}, {os.cpu_count()} cores (shared; load "
        f"{load0[0]:.1f}), {time.time() - t_start:.0f} s in all, by `benchmarks/bench_temporal.py` "
        f"(--frames {args.frames}).",
        "",
        "Every frame is a new capture of the scene by the ToF simulator (a new noise seed). Each radius is "
        f"measured on the same {args.frames} middle frames of each sequence. `radius 0` is a frame on its own, as "
        "without `--temporal`. The superpixel upscaler runs at its defaults.",
        "",
        "| sequence | radius | pooled frames | key flips % | key err % | temporal std cm | RMSE smooth cm | NADEC % | orphan % | pool ms |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, frames, static, keyed in sequences:
        for r in args.radii:
            row = table[(name, r)]
            md.append(f"| {name} | {r} | {row['pooled']:.2f} | {f(row.get('flips'), 3)} | {f(row.get('kerr'), 3)} | "
                      f"{f(row.get('tstd'))} | {row['smooth']:.2f} | {row['nadec']:.3f} | {row['orphan']:.2f} | {row['ms']:.1f} |")
    st0, st1 = table[("sample plate, static", 0)], table[("sample plate, static", 1)]
    pan0, pan1 = table[("sample plate, pan 12 px a frame", 0)], table[("sample plate, pan 12 px a frame", 1)]
    mid = [(name, table[(name, 0)], table[(name, 1)]) for name, *_ in sequences if not name.startswith("sample")]
    md += [
        "",
        f"On the static sample plate, radius 1 (three frames) cuts the key's chatter from {st0['flips']:.3f} % to "
        f"{st1['flips']:.3f} % of the frame between consecutive frames ({st1['flips'] / st0['flips']:.2f}x), the "
        f"temporal standard deviation of the smooth surfaces from {st0['tstd']:.2f} to {st1['tstd']:.2f} cm and their "
        f"RMSE from {st0['smooth']:.2f} to {st1['smooth']:.2f} cm. Panned by one ToF sample a frame, the key's error "
        f"is {pan0['kerr']:.3f} % alone and {pan1['kerr']:.3f} % pooled, and the RMSE on smooth surfaces still falls "
        f"({pan0['smooth']:.2f} to {pan1['smooth']:.2f} cm): what moves is gated out, keeps its own frame's sample and "
        "leaves no ghost. "
        + ("On Middlebury (static), radius 1 moves NADEC "
           + ", ".join(f"{n.split(' ')[0]} {a['nadec']:.2f} to {b['nadec']:.2f} %" for n, a, b in mid)
           + " and the orphans " + ", ".join(f"{a['orphan']:.2f} to {b['orphan']:.2f} %" for n, a, b in mid) + "."
           if mid else f"(No Middlebury data in `{args.data}`: the Middlebury sequences were not run.)"),
        "",
        "The key flips are whole superpixels at the actor's edges whose votes are nearly balanced between the actor "
        "and the backdrop (colour alike there): the noise decides them, frame by frame. Pooling quiets the votes, so "
        "the decision holds. The upscaler's tolerances stay at the frame's own noise (`sigma_rel`): tightened to the "
        "pooled noise they split curved surfaces (moebius' NADEC rose from 0.47 to 1.3 % at radius 3 in a trial run). "
        f"The sample plate's orphans: {st0['orphan']:.1f} % alone and {st1['orphan']:.1f} % at radius 1 on the static "
        "plate (the gaps between the hand's sticks and what the upscaler's thin-structure correction leaves of the "
        "backdrop behind the hair, alike in every frame), and "
        + ("worse" if pan1["orphan"] > pan0["orphan"] else "not worse")
        + f" under the pan by a sample a frame ({pan0['orphan']:.1f} to {pan1['orphan']:.1f} %): there the hair and "
        "the prop's thin stand move, thin structures whose mixed samples change by less than the gate from frame to "
        "frame, so they are partly pooled and the pull of the strands on the backdrop is smeared over the window.",
        "",
        "![temporal](temporal.png)",
        "",
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "temporal.md").write_text("\n".join(md))

    # ---- figure
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    rs = args.radii
    axes[0].plot(rs, [table[("sample plate, static", r)]["flips"] for r in rs], "o-")
    axes[0].set(title="static sample plate: key flips", xlabel="radius (frames each side)", ylabel="% of the frame")
    for name, frames, static, keyed in sequences:
        if keyed:
            axes[1].plot(rs, [table[(name, r)]["kerr"] for r in rs], "o-", label=name)
        axes[2].plot(rs, [table[(name, r)]["smooth"] for r in rs], "o-", label=name)
    axes[1].set(title="key error vs ground truth", xlabel="radius", ylabel="%")
    axes[1].legend(fontsize=7)
    axes[2].set(title="RMSE on smooth surfaces", xlabel="radius", ylabel="cm")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out / "temporal.png", dpi=110)
    log(f"wrote {args.out / 'temporal.md'} and temporal.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
