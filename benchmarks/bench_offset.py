"""ToF rasters that are not a plain rescale of the RGB raster: registered grid vs own footprints.

On a shared-lens rig the ToF raster may sit translated against the RGB raster by any part of a
ToF pixel (the calibration's homography ``[[W/w, 0, tx], [0, H/h, ty], [0, 0, 1]]``), and the
ToF lens may distort. The upscalers take the *aligned grid* (cells of ``W/w x H/h`` RGB pixels
from the frame's corner); :func:`depthkey.register_depth` remaps the raster onto it by nearest
sampling, which moves every measured value, and the depth edges with it, by up to half a
footprint. ``depthkey process`` (:func:`depthkey.pipeline.process_plate`) instead upscales the
raster in its own footprints: against the RGB moved by ``(round(tx), round(ty))`` pixels for a
translation (:func:`depthkey.register.raster_shift`), against the RGB resampled into the ToF's
geometry otherwise (:func:`depthkey.register.tof_raster_maps`), and brings the result back. This
benchmark measures both on the Middlebury scenes at x8 and x16, the ToF simulated
(``depthkey.sim.simulate_tof``, seed 0) with the sensor offset by ``(dx, dy)`` ToF pixels or with
a ToF lens distortion, the superpixel upscaler at its defaults with the simulator's confidence:

* **registered grid**: ``upscale(rgb, register_depth(...).grid, ...)``, the path before;
* **own footprints**: ``process_plate(plate)``, the path now.

Per case: RMSE (cm), and the flying-pixel rates of ``depthkey bench`` at the ground truth's edges
(``between``: between the two surfaces by more than 5 cm; ``orphan``: on no surface within one
ToF pixel). Offset ``(0, 0)`` is the aligned reference (both paths are the same there).

Writes ``benchmarks/results/offset.md``.

Usage::

    .venv/bin/python benchmarks/bench_offset.py [--data ../shared/data]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

OFFSETS = [(0.0, 0.0), (0.5, 0.5), (0.3, -0.2), (-1.4, 0.6)]
#: ToF lens distortions (k1 k2 p1 p2 k3), no offset: the remap moves values by a varying part of a footprint.
DISTORTIONS = [(-0.08, 0.02, 0.0, 0.0, 0.0), (0.05, 0.0, 0.0, 0.0, 0.0)]
CASES = [(off, None) for off in OFFSETS] + [((0.0, 0.0), d) for d in DISTORTIONS]
SCENES = ["art_big", "books_big", "moebius_big"]


def log(msg: str) -> None:
    print(f"[bench_offset {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data"), help="folder with the Middlebury data")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    args = ap.parse_args(argv)

    from depthkey import bench
    from depthkey.color import decode_to_linear
    from depthkey.metrics import flying_pixel_rate, rmse
    from depthkey.pipeline import ProcessConfig, process_plate
    from depthkey.plate import Plate
    from depthkey.register import register_depth
    from depthkey.sim import simulate_tof
    from depthkey.upscale import upscale

    mb = os.path.join(args.data, "middlebury2005_fullsize_park_noisy")
    if not os.path.isdir(mb):
        raise SystemExit(f"bench_offset: no Middlebury data in {args.data} (expected {mb})")
    t_start = time.time()
    rows = []
    for scene in SCENES:
        bgr, gt = bench.read_middlebury(args.data, scene)
        rgb = decode_to_linear(bgr[..., ::-1].astype(np.float32) / 255.0, "srgb")
        H, W = gt.shape
        for f in (8, 16):
            for off, dist in CASES:
                cap = simulate_tof(gt, rgb, tof_size=(W // f, H // f), seed=0, offset=off, distortion=dist)
                reg = register_depth(cap.depth, cap.calib, (W, H), base=None, confidence=cap.confidence)
                grid = upscale(rgb, reg.grid, method="superpixel", confidence=reg.confidence)
                own = process_plate(Plate(rgb=rgb, depth=cap.depth, calib=cap.calib, confidence=cap.confidence),
                                    ProcessConfig()).depth
                m = []
                for d in (grid, own):
                    m.append((100 * rmse(d, gt),
                              100 * flying_pixel_rate(d, gt, edge_width=f, noise=0.05, noise_relative=0.0),
                              100 * flying_pixel_rate(d, gt, edge_width=f, noise=0.05, rule="orphan")))
                case = f"({off[0]:g}, {off[1]:g})" if dist is None else f"k1 {dist[0]:g}, k2 {dist[1]:g}"
                rows.append((scene.replace("_big", ""), f, case, m[0], m[1]))
                log(f"{scene} x{f} {case}: grid {m[0][0]:.2f} cm / {m[0][2]:.2f} %, own {m[1][0]:.2f} cm / "
                    f"{m[1][2]:.2f} %")

    def mean(sel, k, i):
        return float(np.mean([r[k][i] for r in sel]))

    offset_rows = [r for r in rows if r[2] != "(0, 0)"]
    lines = [
        "# ToF rasters offset or distorted against the RGB: registered grid vs own footprints",
        "",
        f"Run {time.strftime('%Y-%m-%d %H:%M')} on {platform.machine()}, {os.cpu_count()} cores (shared), "
        f"{time.time() - t_start:.0f} s, by `benchmarks/bench_offset.py`.",
        "",
        "The Middlebury scenes, the ToF simulated at x8 and x16 with the sensor offset by (dx, dy) ToF pixels or a "
        "ToF lens distortion (k1, k2); the "
        "superpixel upscaler at its defaults. *registered grid*: the raster remapped onto the RGB-aligned grid by "
        "nearest sampling (`register_depth`), then upscaled (the path before); *own footprints*: `process_plate`, "
        "which upscales the raster in its own footprints against the RGB moved by the offset rounded to whole "
        "pixels, or resampled into the ToF's geometry where there is distortion. between % / orphan %: `depthkey bench`'s flying-pixel rates at the ground truth's edges.",
        "",
        "| scene | factor | offset (ToF px) or ToF distortion | RMSE cm, grid | RMSE cm, own | between %, grid | between %, own | "
        "orphan %, grid | orphan %, own |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, f, off, g, o in rows:
        lines.append(f"| {name} | x{f} | {off} | {g[0]:.2f} | {o[0]:.2f} | {g[1]:.1f} | {o[1]:.1f} | "
                     f"{g[2]:.2f} | {o[2]:.2f} |")
    aligned = [r for r in rows if r[2] == "(0, 0)"]
    for label, sel in (("**mean, offset and distortion cases**", offset_rows), ("mean, aligned (0, 0)", aligned)):
        lines.append(f"| {label} | | | " + " | ".join(
            f"{mean(sel, k, i):.{2 if i != 1 else 1}f}" for i in range(3) for k in (3, 4)) + " |")
    lines.append("")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "offset.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, path)
    log(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
