"""The benchmark harness behind ``depthkey bench`` / ``make bench``.

It reproduces the shape of Hach et al. 2016's evaluation on real data:

* **Table 1** (``upscaling.md``): every method of :data:`depthkey.upscale.UPSCALE_METHODS`
  on every scene, NADEC in % (Eq. 6, object mask + bicubic base), best in bold, plus RMSE,
  RMSE on smooth surfaces, flying-pixel rate and run time per frame;
* **Figure 9** (``nadec_vs_superpixels.png``): NADEC versus the number of superpixels for the
  superpixel upscaler with every superpixel engine, when the superpixel upscaler exists;
* **Figure 10** (``crops.png``): a crop grid of every method's depth at an edge.

Scenes
------
``sample:<name>``
    The bundled rendered plates in ``samples/`` (their ToF capture and ground-truth part).
``<scene>-sim-x8`` / ``-sim-x16``
    Middlebury 2005 full-size scenes (``../shared/data/``), GT disparity converted to metres
    (``Z_mm = 3740 * 160 / (v + 200)``), ToF capture simulated by :mod:`depthkey.sim` with
    footprints of 8x8 / 16x16 pixels (mixed depths at every edge).
``<scene>-noisy-x8`` / ``-noisy-x16``
    The noisy low-resolution inputs provided with the data (``depth_3_n.png``,
    ``depth_4_n.png``: the ground truth averaged over 8x8 / 16x16 blocks, in disparity, plus
    noise; so their edge samples are mixed too, like a ToF footprint's, but linearly in
    disparity instead of as phasors: their edge samples match the block means of the ground
    truth within the noise, about 2 cm, and miss the point samples by about 6 cm).

The NADEC object mask of a Middlebury scene is the nearest large ground-truth depth segment
(the connected region without depth jumps of smallest median depth among those covering at
least 2 % of the frame); of a sample plate, its ``mask.actor`` channel. Like the paper's
rotoscoped test patches, NADEC is evaluated in 12 square patches of 8x8 ToF pixels centred on
the mask's boundary (spread along it by farthest-point sampling) and averaged: each patch has its
own mu +- 3 sigma of object and remainder from the bicubic base.

Times are wall-clock seconds of one ``upscale`` call (after a warm-up call that compiles numba
kernels), measured in the same run for every method; the 1080p column is timed on a
1920x1080 RGB + 160x90 ToF frame.
"""

from __future__ import annotations

import glob
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import DepthKeyError, ParameterError

__all__ = ["Scene", "load_scenes", "run_upscaling_bench", "main"]

MIDDLEBURY_2005 = ("art_big", "books_big", "moebius_big")

#: Table-1 rows that are settings of the superpixel upscaler rather than methods of their own.
SUPERPIXEL_SETTINGS = {
    "superpixel-paper": "the plain method of Hach et al. (every extension off: ``SUPERPIXEL_PAPER``)",
    "superpixel-fast": "the preview setting (``preview=True``, ``depthkey process --fast``)",
}


def run_method(name: str, rgb: np.ndarray, grid: np.ndarray, confidence: np.ndarray | None = None) -> np.ndarray:
    """Upscale with a method of ``UPSCALE_METHODS`` or a setting of :data:`SUPERPIXEL_SETTINGS`.

    ``confidence`` (the ToF's, on the grid) goes to the superpixel upscaler, as the pipeline gives
    it a plate's; the other methods have no use for it."""
    from .upscale import upscale
    from .upscale.superpixel import PAPER

    if name == "superpixel-paper":
        return upscale(rgb, grid, method="superpixel", **PAPER)
    if name == "superpixel-fast":
        return upscale(rgb, grid, method="superpixel", preview=True, confidence=confidence)
    if name == "superpixel":
        return upscale(rgb, grid, method="superpixel", confidence=confidence)
    return upscale(rgb, grid, method=name)


PATCHES = 12


@dataclass
class Scene:
    """One benchmark frame: RGB, the registered low-res ToF grid and the ground truth."""

    name: str
    rgb: np.ndarray  # (H, W, 3) scene-linear
    grid: np.ndarray  # (h, w) metres, aligned grid
    gt: np.ndarray  # (H, W) metres
    mask: np.ndarray  # (H, W) bool, NADEC object
    base: np.ndarray = field(default=None)  # (H, W) bicubic base
    smooth: np.ndarray = field(default=None)  # (H, W) bool, away from GT edges
    patches: list = field(default_factory=list)  # NADEC test patches (y0, y1, x0, x1)
    confidence: np.ndarray = field(default=None)  # (h, w) the ToF's confidence on the grid, or None

    def finish(self) -> "Scene":
        from scipy import ndimage

        from .metrics import depth_edges
        from .upscale import upscale

        self.base = upscale(self.rgb, self.grid, method="bicubic")
        factor = self.rgb.shape[1] / self.grid.shape[1]
        edges = depth_edges(self.gt)
        self.smooth = ~ndimage.binary_dilation(edges, iterations=int(round(2 * factor))) & np.isfinite(self.gt)
        self.patches = edge_patches(self.mask, size=int(round(8 * factor)))
        return self


def edge_patches(mask: np.ndarray, *, size: int, count: int = PATCHES) -> list[tuple[int, int, int, int]]:
    """Square NADEC test patches centred on the object mask's boundary, spread along it.

    Like the paper's rotoscoped test patches (head, hand, elbow ...): each holds object and
    remainder; the centres are chosen by farthest-point sampling of the boundary pixels.
    """
    from scipy import ndimage

    edge = mask & ~ndimage.binary_erosion(mask)
    ys, xs = np.nonzero(edge)
    if ys.size == 0:
        return []
    H, W = mask.shape
    half = size // 2
    pts = np.stack([ys, xs], 1).astype(np.float64)
    chosen = [len(pts) // 2]
    dist = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    while len(chosen) < min(count, len(pts)):
        i = int(np.argmax(dist))
        if dist[i] < half:
            break
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(pts - pts[i], axis=1))
    patches = []
    for i in chosen:
        cy = int(np.clip(ys[i], half, H - half))
        cx = int(np.clip(xs[i], half, W - half))
        p = (cy - half, cy + half, cx - half, cx + half)
        sub = mask[p[0]:p[1], p[2]:p[3]]
        if sub.any() and not sub.all():
            patches.append(p)
    return patches


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _nearest_segment_mask(gt: np.ndarray) -> np.ndarray:
    from .metrics import depth_segments

    seg = depth_segments(gt, threshold=0.03)
    n = int(seg.max()) + 1
    flat = seg.ravel()
    ok = flat >= 0
    counts = np.bincount(flat[ok], minlength=n)
    big = np.nonzero(counts >= 0.02 * gt.size)[0]
    if big.size == 0:
        big = np.array([int(np.argmax(counts))])
    medians = [float(np.median(gt[seg == s])) for s in big]
    return seg == big[int(np.argmin(medians))]


def _read_png(path: str, flags) -> np.ndarray:
    import cv2

    im = cv2.imread(path, flags)
    if im is None:
        raise ParameterError(f"{path}: cannot read image")
    return im


def _read_depth_png(path: str) -> np.ndarray:
    """A Middlebury 2005 depth PNG (disparity-coded) in metres: ``Z_mm = 3740 * 160 / (v + 200)``."""
    import cv2

    v = _read_png(path, cv2.IMREAD_UNCHANGED).astype(np.float32)
    if v.ndim == 3:
        v = v[..., 0]
    return (3740.0 * 160.0 / (v + 200.0) / 1000.0).astype(np.float32)


def read_middlebury(data_dir: str, scene: str) -> tuple[np.ndarray, np.ndarray]:
    """A Middlebury 2005 full-size scene as stored: its colour image (BGR uint8) and its
    ground-truth depth in metres."""
    import cv2

    folder = os.path.join(data_dir, "middlebury2005_fullsize_park_noisy", scene)
    bgr = _read_png(os.path.join(folder, f"{scene}_color.png"), cv2.IMREAD_COLOR)
    return bgr, _read_depth_png(os.path.join(folder, f"{scene}_gth.png"))


def load_middlebury(data_dir: str, scene: str, *, factors=(8, 16), noisy=True, seed=0) -> list[Scene]:
    """Middlebury 2005 full-size scene -> simulated ToF (x8, x16) and the provided noisy inputs."""
    from .color import decode_to_linear
    from .sim import simulate_tof

    folder = os.path.join(data_dir, "middlebury2005_fullsize_park_noisy", scene)
    bgr, gt = read_middlebury(data_dir, scene)
    rgb = decode_to_linear(bgr[..., ::-1].astype(np.float32) / 255.0, "srgb")
    H, W = gt.shape
    mask = _nearest_segment_mask(gt)
    short = scene.replace("_big", "")
    scenes = []
    for f in factors:
        cap = simulate_tof(gt, rgb, tof_size=(W // f, H // f), seed=seed)
        scenes.append(Scene(f"{short}-sim-x{f}", rgb, cap.depth, gt, mask, confidence=cap.confidence).finish())
    if noisy:
        for f in factors:
            k = int(round(np.log2(f)))
            path = os.path.join(folder, f"depth_{k}_n.png")
            if not os.path.exists(path):
                continue
            z = _read_depth_png(path)
            # the provided sample (i, j) sits at pixel 2^k i + 2^k/2 - 1 (0-based): half an RGB
            # pixel left/up of our aligned grid's centre, an offset we ignore (< 1/16 sample)
            h, w = z.shape
            scenes.append(Scene(f"{short}-noisy-x{f}", rgb[: h * f, : w * f], z, gt[: h * f, : w * f], mask[: h * f, : w * f]).finish())
    return scenes


def load_sample(path: str) -> Scene:
    from .plate import read_plate
    from .register import register_depth

    plate = read_plate(path)
    if "Z" not in plate.ground_truth:
        raise ParameterError(f"{path}: sample plate has no ground-truth part")
    reg = register_depth(plate.depth, plate.calib, plate.rgb_size, base=None, confidence=plate.confidence)
    gt = np.where(plate.ground_truth["Z"] > 0, plate.ground_truth["Z"], np.nan).astype(np.float32)
    mask = plate.ground_truth.get("mask.actor")
    mask = (mask > 0.5) if mask is not None else _nearest_segment_mask(gt)
    name = os.path.basename(path).split(".")[0]
    return Scene(f"sample-{name}", plate.rgb, reg.grid, gt, mask, confidence=reg.confidence).finish()


def load_scenes(*, data_dir: str | None, samples_dir: str | None, quick: bool = False) -> list[Scene]:
    scenes: list[Scene] = []
    if samples_dir and os.path.isdir(samples_dir):
        for path in sorted(glob.glob(os.path.join(samples_dir, "*.exr"))):
            _progress(f"loading sample {path}")
            scenes.append(load_sample(path))
    if data_dir and os.path.isdir(data_dir):
        names = MIDDLEBURY_2005[:1] if quick else MIDDLEBURY_2005
        for scene in names:
            _progress(f"loading Middlebury {scene} (simulating ToF x8, x16)")
            scenes.extend(load_middlebury(data_dir, scene, noisy=not quick))
    else:
        _progress(f"no development data at {data_dir!r}: Middlebury scenes skipped")
    if not scenes:
        raise DepthKeyError("no benchmark scene found (samples/ and ../shared/data/ are both missing)")
    return scenes


# ---------------------------------------------------------------------------- measuring


@dataclass
class Row:
    method: str
    scene: str
    nadec: float
    rmse: float
    rmse_smooth: float
    flying: float
    seconds: float
    orphan: float = float("nan")


def scene_nadec(scene: Scene, depth: np.ndarray) -> float:
    """Mean NADEC (Eq. 6) over the scene's edge patches."""
    from .metrics import nadec

    return float(np.mean([nadec(depth, scene.mask, scene.base, patch=p).nadec for p in scene.patches]))


def _evaluate(scene: Scene, depth: np.ndarray, method: str, seconds: float) -> Row:
    from .metrics import flying_pixel_rate, rmse

    factor = scene.rgb.shape[1] / scene.grid.shape[1]
    return Row(
        method=method,
        scene=scene.name,
        nadec=scene_nadec(scene, depth),
        rmse=rmse(depth, scene.gt),
        rmse_smooth=rmse(depth, scene.gt, mask=scene.smooth),
        flying=float(flying_pixel_rate(depth, scene.gt, edge_width=int(round(factor)), noise=0.05, noise_relative=0.0)),
        seconds=seconds,
        orphan=float(flying_pixel_rate(depth, scene.gt, edge_width=int(round(factor)), noise=0.05, rule="orphan")),
    )


def _timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def time_1080p(methods: list[str], *, repeat: int = 1) -> dict[str, float]:
    """Seconds per 1920x1080 RGB + 160x90 ToF frame for each method (same run, warm kernels)."""
    rng = np.random.default_rng(0)
    H, W = 1080, 1920
    yy, xx = np.mgrid[0:H, 0:W]
    fg = (xx - 900) ** 2 / 350**2 + (yy - 600) ** 2 / 420**2 < 1
    rgb = np.where(fg[..., None], np.float32([0.5, 0.25, 0.15]), np.float32([0.15, 0.2, 0.3])).astype(np.float32)
    rgb = rgb + rng.normal(0, 0.01, rgb.shape).astype(np.float32)
    rgb = np.clip(rgb, 0, None)
    gt = np.where(fg, 1.8, 3.5).astype(np.float32)
    from .sim import simulate_tof

    cap = simulate_tof(gt, rgb, tof_size=(160, 90))
    grid, conf = cap.depth, cap.confidence
    small_rgb, small, small_conf = rgb[:108, :192], grid[:9, :16], conf[:9, :16]
    times = {}
    for m in methods:
        run_method(m, small_rgb, small, small_conf)  # warm-up: numba compilation ...
        run_method(m, rgb, grid, conf)  # ... and the kernels only a full frame reaches
        best = np.inf
        for _ in range(repeat):
            _, dt = _timed(run_method, m, rgb, grid, conf)
            best = min(best, dt)
        times[m] = best
        _progress(f"  1080p {m:8s} {best:7.3f} s")
    return times


def run_upscaling_bench(scenes: list[Scene], methods: list[str]) -> list[Row]:
    rows = []
    total = len(scenes) * len(methods)
    k = 0
    for scene in scenes:
        for m in methods:
            k += 1
            depth, dt = _timed(run_method, m, scene.rgb, scene.grid, scene.confidence)
            row = _evaluate(scene, depth, m, dt)
            rows.append(row)
            _progress(f"[{k:3d}/{total}] {scene.name:22s} {m:10s} NADEC {100 * row.nadec:6.2f} %  RMSE {100 * row.rmse:6.2f} cm  {dt:6.2f} s")
    return rows


# ---------------------------------------------------------------------------- reporting


def _fmt(v: float, best: bool, digits: int = 2) -> str:
    s = f"{v:.{digits}f}" if np.isfinite(v) else "n/a"
    return f"**{s}**" if best else s


def table_markdown(rows: list[Row], methods: list[str], scenes: list[str], times: dict[str, float]) -> str:
    by = {(r.method, r.scene): r for r in rows}
    lines = []
    head = "| method | " + " | ".join(scenes) + " | mean | RMSE cm | RMSE smooth cm | flying % | orphan % | s/frame 1080p |"
    lines += [head, "|" + "---|" * (len(scenes) + 7)]
    means = {m: float(np.mean([by[(m, s)].nadec for s in scenes])) for m in methods}
    best_scene = {s: min(by[(m, s)].nadec for m in methods) for s in scenes}
    best_mean = min(means.values())
    for m in methods:
        cells = [_fmt(100 * by[(m, s)].nadec, by[(m, s)].nadec == best_scene[s]) for s in scenes]
        rm = np.nanmean([by[(m, s)].rmse for s in scenes]) * 100
        rs = np.nanmean([by[(m, s)].rmse_smooth for s in scenes]) * 100
        fl = np.nanmean([by[(m, s)].flying for s in scenes]) * 100
        orph = np.nanmean([by[(m, s)].orphan for s in scenes]) * 100
        t = times.get(m, float("nan"))
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {_fmt(100 * means[m], means[m] == best_mean)} | {rm:.2f} | {rs:.2f} | {fl:.2f} | {orph:.2f} |"
                     f" {t:.3f} |")
    return "\n".join(lines)


def crop_figure(path: str, scene: Scene, depths: dict[str, np.ndarray]) -> None:
    """Figure 10: crops of every method's depth at an edge of the object mask."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import ndimage

    edge = scene.mask ^ ndimage.binary_erosion(scene.mask)
    ys, xs = np.nonzero(edge)
    H, W = scene.gt.shape
    size = max(64, min(H, W) // 5)
    i = len(ys) // 2
    cy = int(np.clip(ys[i], size // 2, H - size // 2))
    cx = int(np.clip(xs[i], size // 2, W - size // 2))
    sl = (slice(cy - size // 2, cy + size // 2), slice(cx - size // 2, cx + size // 2))
    panels = {"RGB": None, "ground truth": scene.gt, **depths}
    vals = scene.gt[sl][np.isfinite(scene.gt[sl])]
    lo, hi = np.percentile(vals, [1, 99])
    n = len(panels)
    cols = min(5, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3 * rows))
    for ax in np.ravel(axes):
        ax.axis("off")
    from .viz import display_rgb

    for ax, (name, d) in zip(np.ravel(axes), panels.items()):
        if d is None:
            ax.imshow(display_rgb(scene.rgb[sl]))
        else:
            ax.imshow(d[sl], cmap="turbo_r", vmin=lo, vmax=hi, interpolation="nearest")
        ax.set_title(name, fontsize=10)
    fig.suptitle(f"{scene.name}: depth at an object edge (crop {size}x{size} px)")
    fig.tight_layout()
    _savefig(fig, path)


def _savefig(fig, path: str) -> None:
    import matplotlib.pyplot as plt

    from ._io import atomic_output

    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def sweep_figure(path: str, sweep: dict[str, list[tuple[int, float]]], bicubic: float, scene_names: list[str]) -> None:
    """Figure 9: NADEC versus number of superpixels for every superpixel engine."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, pts in sweep.items():
        pts = sorted(pts)
        ax.plot([p[0] for p in pts], [100 * p[1] for p in pts], marker="o", label=name)
    ax.axhline(100 * bicubic, color="gray", ls="--", label="bicubic")
    ax.set_xscale("log")
    ax.set_xlabel("number of superpixels")
    ax.set_ylabel("NADEC (%), mean over scenes")
    ax.set_title("NADEC vs superpixel count (" + ", ".join(scene_names) + ")", fontsize=9)
    ax.legend()
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    _savefig(fig, path)


def _write_text(path: str, text: str) -> None:
    from ._io import atomic_output

    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)


def main(argv: list[str] | None = None) -> int:
    import argparse
    import platform

    from .upscale import UPSCALE_METHODS

    p = argparse.ArgumentParser(prog="depthkey bench", description="Run the upscaling benchmark (Table 1, Figures 9 and 10).")
    p.add_argument("--data", default=os.path.join("..", "shared", "data"), help="development data folder (default ../shared/data)")
    p.add_argument("--samples", default="samples", help="folder of sample plates with ground truth")
    p.add_argument("--out", default=os.path.join("benchmarks", "results"), help="results folder")
    p.add_argument("--methods", nargs="*", help="subset of methods (default: all)")
    p.add_argument("--quick", action="store_true", help="one Middlebury scene, no noisy inputs")
    p.add_argument("--no-sweep", action="store_true", help="skip the NADEC-vs-superpixel-count sweep (Figure 9)")
    p.add_argument("--sweep-only", action="store_true", help="only the sweep (Figure 9), into superpixel_sweep.md")
    p.add_argument("--superpixels-only", action="store_true",
                   help="only the superpixel quality benchmark (boundary recall / UE vs Middlebury), superpixel_quality.md")
    args = p.parse_args(argv)
    methods = args.methods or list(UPSCALE_METHODS) + list(SUPERPIXEL_SETTINGS)
    os.makedirs(args.out, exist_ok=True)
    t_start = time.time()
    if args.superpixels_only:
        _progress(f"wrote {run_superpixel_quality(args.data, args.out)}")
        return 0
    scenes = load_scenes(data_dir=args.data, samples_dir=args.samples, quick=args.quick)
    if args.sweep_only:
        _write_sweep(scenes, args.out, t_start)
        return 0
    _progress("timing every method on a 1920x1080 / 160x90 frame")
    times = time_1080p(methods)
    rows = run_upscaling_bench(scenes, methods)
    names = [s.name for s in scenes]
    md = [
        "# Upscaling benchmark (Hach et al. 2016, Table 1 layout)",
        "",
        f"Run {time.strftime('%Y-%m-%d %H:%M')} on {platform.machine()} ({os.cpu_count()} cores), {time.time() - t_start:.0f} s in all.",
        "NADEC in % (lower is better, best per scene in **bold**); RMSE over all pixels and over smooth",
        "surfaces (farther than two ToF pixels from a GT depth edge); flying % = pixels near GT edges whose",
        "depth lies between the two surfaces by more than 5 cm; orphan % = those of them whose depth no ground-truth",
        "pixel within one ToF pixel has either (depths that belong to nothing: the ground truth scores 0, where it",
        "scores several % flying on slanted surfaces); s/frame on 1920x1080 RGB + 160x90 ToF.",
        "",
        table_markdown(rows, methods, names, times),
        "",
        "Scenes: `sample-*` rendered plates of `samples/`; `*-sim-x8/x16` Middlebury 2005 with the ToF capture",
        "simulated by `depthkey.sim` (8x8 / 16x16 footprints); `*-noisy-x8/x16` the provided noisy low-res",
        "inputs (ground truth averaged over the blocks in disparity, plus noise: mixed at the edges too, linearly). "
        "See `depthkey/bench.py` for the NADEC masks.",
        "",
        "![crops](crops.png)",
    ]
    # Figure 10 on the first scene with flying pixels
    fig_scene = scenes[0]
    depths = {m: run_method(m, fig_scene.rgb, fig_scene.grid, fig_scene.confidence) for m in methods}
    crop_figure(os.path.join(args.out, "crops.png"), fig_scene, depths)
    if not args.no_sweep and "superpixel" in methods:
        _write_sweep(scenes, args.out, t_start)
    md += ["", "The NADEC-versus-superpixel-count sweep (Figure 9) is in [superpixel_sweep.md](superpixel_sweep.md)."]
    if not args.no_sweep and args.data and os.path.isdir(args.data):
        run_superpixel_quality(args.data, args.out)
    _write_text(os.path.join(args.out, "upscaling.md"), "\n".join(md) + "\n")
    _progress(f"wrote {os.path.join(args.out, 'upscaling.md')} and figures in {args.out}")
    return 0


def _write_sweep(scenes: list[Scene], out: str, t_start: float) -> None:
    """Figure 9: NADEC of the superpixel upscaler versus the number of superpixels, every engine."""
    import platform

    from .superpixels import SUPERPIXEL_METHODS
    from .upscale import upscale

    sim = [s for s in scenes if s.name.endswith("-sim-x8") or s.name.startswith("sample")]
    counts = (250, 500, 1000, 2000, 4000, 8000, 16000)
    sweep: dict[str, list[tuple[int, float]]] = {}
    seconds: dict[str, list[float]] = {}
    for engine in SUPERPIXEL_METHODS:
        pts = []
        for n in counts:
            vals, times = [], []
            for s in sim:
                try:
                    d, dt = _timed(upscale, s.rgb, s.grid, method="superpixel", segmentation=engine, n_segments=n)
                except DepthKeyError as exc:
                    _progress(f"sweep {engine} n={n}: {exc}")
                    break
                vals.append(scene_nadec(s, d))
                times.append(dt)
            if len(vals) == len(sim):
                pts.append((n, float(np.mean(vals))))
                seconds.setdefault(engine, []).append(float(np.mean(times)))
                _progress(f"sweep {engine:6s} n={n:5d} NADEC {100 * pts[-1][1]:6.2f} %  {np.mean(times):6.2f} s")
        sweep[engine] = pts
    bic = float(np.mean([scene_nadec(s, s.base) for s in sim]))
    sweep_figure(os.path.join(out, "nadec_vs_superpixels.png"), sweep, bic, [s.name for s in sim])
    lines = [
        "# NADEC versus number of superpixels (Hach et al. 2016, Figure 9)",
        "",
        f"Run {time.strftime('%Y-%m-%d %H:%M')} on {platform.machine()} ({os.cpu_count()} cores).",
        "The superpixel upscaler (`upscale(..., method='superpixel')`, its defaults) with every engine of",
        "`SUPERPIXEL_METHODS`; NADEC in % averaged over " + ", ".join(f"`{s.name}`" for s in sim) + f"; bicubic: {100 * bic:.2f} %.",
        "",
        "| engine | " + " | ".join(str(n) for n in counts) + " |",
        "|---|" + "---|" * len(counts),
    ]
    for engine, pts in sweep.items():
        by = dict(pts)
        lines.append(f"| {engine} | " + " | ".join(f"{100 * by[n]:.2f}" if n in by else "n/a" for n in counts) + " |")
    lines += ["", "![NADEC vs superpixels](nadec_vs_superpixels.png)", ""]
    _write_text(os.path.join(out, "superpixel_sweep.md"), "\n".join(lines))


def superpixel_quality_scenes(data_dir: str) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, scene-linear RGB, GT depth or inverse disparity) of the Middlebury scenes with GT."""
    import cv2

    from .color import decode_to_linear

    out = []
    for scene in MIDDLEBURY_2005:
        folder = os.path.join(data_dir, "middlebury2005_fullsize_park_noisy", scene)
        if not os.path.isdir(folder):
            continue
        bgr, gt = read_middlebury(data_dir, scene)
        out.append((scene.replace("_big", ""), bgr, gt))
    for scene in ("Teddy", "Cones"):
        folder = os.path.join(data_dir, "middlebury2003", scene)
        if not os.path.isdir(folder):
            continue
        bgr = _read_png(os.path.join(folder, "im2.png"), cv2.IMREAD_COLOR)
        d = _read_png(os.path.join(folder, "disp2.png"), cv2.IMREAD_UNCHANGED).astype(np.float32)
        d = d[..., 0] if d.ndim == 3 else d
        # depth ~ 1 / disparity (no calibration); 0 = unknown
        out.append((scene.lower(), bgr, np.where(d > 0, 100.0 / np.maximum(d, 1e-6), np.nan).astype(np.float32)))
    return [(n, decode_to_linear(b[..., ::-1].astype(np.float32) / 255.0, "srgb"), g) for n, b, g in out]


def run_superpixel_quality(data_dir: str, out: str, *, counts=(500, 1000, 2000, 4000, 8000, 14000)) -> str:
    """Boundary recall / undersegmentation error of every engine against Middlebury depth edges."""
    import platform

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .metrics import (achievable_segmentation_accuracy, boundary_recall, corrected_undersegmentation_error,
                          depth_edges, depth_segments, undersegmentation_error)
    from .superpixels import SUPERPIXEL_METHODS, segment

    scenes = superpixel_quality_scenes(data_dir)
    if not scenes:
        raise DepthKeyError(f"no Middlebury ground truth under {data_dir!r}")
    res: dict[str, dict[int, list[tuple[float, float, float, float, float]]]] = {}
    for name, rgb, gt in scenes:
        seg = depth_segments(gt, threshold=0.03)
        edges = depth_edges(gt, threshold=0.03)
        for engine in SUPERPIXEL_METHODS:
            for n in counts:
                try:
                    labels, dt = _timed(segment, rgb, method=engine, n_segments=n)
                except DepthKeyError as exc:
                    _progress(f"superpixels {engine} n={n} on {name}: {exc}")
                    continue
                vals = (boundary_recall(labels, edges), undersegmentation_error(labels, seg),
                        corrected_undersegmentation_error(labels, seg), achievable_segmentation_accuracy(labels, seg), dt)
                res.setdefault(engine, {}).setdefault(n, []).append(vals)
                _progress(f"superpixels {name:8s} {engine:6s} n={n:5d} BR {vals[0]:.3f} UE {vals[1]:.3f} "
                          f"CUE {vals[2]:.3f} ASA {vals[3]:.3f} {dt:6.2f} s")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for engine, by in res.items():
        ns = sorted(by)
        for ax, k, label in zip(axes, (0, 1, 2), ("boundary recall (2 px)", "undersegmentation error (Papon Eq. 5)",
                                                   "corrected undersegmentation error")):
            ax.plot(ns, [np.mean([v[k] for v in by[n]]) for n in ns], marker="o", label=engine)
            ax.set_xscale("log")
            ax.set_xlabel("number of superpixels")
            ax.set_title(label, fontsize=10)
            ax.grid(True, alpha=0.3)
    axes[0].legend()
    fig.suptitle("Superpixels against Middlebury depth edges (mean over " + ", ".join(n for n, _, _ in scenes) + ")", fontsize=10)
    fig.tight_layout()
    _savefig(fig, os.path.join(out, "superpixel_quality.png"))
    lines = [
        "# Superpixel quality against ground-truth depth edges",
        "",
        f"Run {time.strftime('%Y-%m-%d %H:%M')} on {platform.machine()} ({os.cpu_count()} cores). Scenes: "
        + ", ".join(f"`{n}` ({g.shape[1]}x{g.shape[0]})" for n, _, g in scenes)
        + " from `../shared/data/` (Middlebury 2005 full size, 2003 Teddy/Cones).",
        "Ground truth: the depth discontinuities (relative depth jump > 3 %; 2003: inverse disparity, unknown",
        "pixels excluded) and the connected segments between them. BR = boundary recall (2 px tolerance),",
        "UE = undersegmentation error (Papon et al. Eq. 5), CUE = corrected UE (Morris et al.), ASA = achievable",
        "segmentation accuracy; time = seconds per frame at these sizes (segmentation only). Means over scenes.",
        "",
        "| engine | n | BR | UE | CUE | ASA | s/frame |",
        "|---|---|---|---|---|---|---|",
    ]
    for engine, by in res.items():
        for n in sorted(by):
            m = np.mean(np.array(by[n]), axis=0)
            lines.append(f"| {engine} | {n} | {m[0]:.3f} | {m[1]:.3f} | {m[2]:.3f} | {m[3]:.4f} | {m[4]:.2f} |")
    lines += ["", "![superpixel quality](superpixel_quality.png)", ""]
    path = os.path.join(out, "superpixel_quality.md")
    _write_text(path, "\n".join(lines))
    return path


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
