"""Speed of depthkey's ERS and CRS superpixels against scikit-image SLIC at 1080p.

Usage::

    .venv/bin/python benchmarks/bench_ers_crs_speed.py [--repeats 3] [--exact] [--out PATH]

The frame is the Middlebury 2005 "art" colour image, resized to 1920 x 1080 with
``cv2.resize`` (INTER_AREA) and decoded from sRGB to scene-linear float32. Every method
is timed end to end in the same run (colour conversion included): depthkey's ``ers`` and
``crs`` on the linear image, ``skimage.segmentation.slic`` (default settings) on the
sRGB-encoded float image, which is what it expects. Each configuration runs
``--repeats`` times, interleaved, after one warm-up call per method (numba compiles on
first use); the table gives the median and the ratio to SLIC's median at the same
count. ``--exact`` also times ERS with ``micro_size=1`` (the original single greedy,
~40 s per call, run once).

The markdown table is printed and written to ``benchmarks/results/ers_crs_speed.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import cv2
import numba
import numpy as np
from skimage.segmentation import slic

from depthkey.superpixels.crs import crs
from depthkey.superpixels.ers import ers

IMAGE = Path("/work/shared/data/middlebury2005_fullsize_park_noisy/art_big/art_big_color.png")
COUNTS = (2000, 14000)
BARS = {"ers": 2.5, "crs": 0.7}  # allowed time relative to skimage SLIC


def load_frame(path: Path = IMAGE):
    """(sRGB float32 in [0, 1], scene-linear float32), both 1080 x 1920 x 3."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise SystemExit(f"cannot read {path}")
    rgb8 = cv2.resize(bgr[:, :, ::-1], (1920, 1080), interpolation=cv2.INTER_AREA)
    srgb = np.ascontiguousarray(rgb8, dtype=np.float32) / 255.0
    try:
        from depthkey.color import decode_to_linear

        linear = decode_to_linear(srgb, "srgb")
    except ImportError:  # pragma: no cover - depthkey.color is part of the package
        linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    return srgb, np.ascontiguousarray(linear, dtype=np.float32)


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--exact", action="store_true", help="also time exact ERS once")
    parser.add_argument(
        "--out", type=Path,
        default=Path(__file__).resolve().parent / "results" / "ers_crs_speed.md",
    )
    args = parser.parse_args(argv)

    srgb, linear = load_frame()
    methods = {
        "skimage slic": lambda k: slic(srgb, n_segments=k, start_label=0),
        "depthkey ers": lambda k: ers(linear, n_segments=k),
        "depthkey crs": lambda k: crs(linear, n_segments=k),
    }
    # warm-up: numba compilation (cached on disk after the first run) and imports
    small = np.ascontiguousarray(linear[:270, :480])
    ers(small, n_segments=100)
    crs(small, n_segments=100)
    slic(srgb[:270, :480], n_segments=100, start_label=0)

    times = {(name, k): [] for name in methods for k in COUNTS}
    n_out = {}
    for _ in range(args.repeats):
        for k in COUNTS:
            for name, fn in methods.items():
                dt, labels = timed(lambda fn=fn, k=k: fn(k))
                times[(name, k)].append(dt)
                n_out[(name, k)] = int(labels.max()) + 1
    exact = {}
    if args.exact:
        for k in COUNTS:
            dt, labels = timed(lambda k=k: ers(linear, n_segments=k, micro_size=1))
            exact[k] = (dt, int(labels.max()) + 1)

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    lines = [
        "# ERS / CRS speed at 1920 x 1080",
        "",
        f"Frame: {IMAGE.name} resized to 1920 x 1080, sRGB-decoded to scene-linear. "
        f"Median of {args.repeats} interleaved runs per cell, colour conversion included.",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"numba threads {numba.get_num_threads()}, load average at the end "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}.",
        "",
        "| method | n_segments | segments out | median time [s] | min [s] | vs slic | bar "
        "| meets bar |",
        "|---|---:|---:|---:|---:|---:|---:|:---:|",
    ]
    for k in COUNTS:
        ref = statistics.median(times[("skimage slic", k)])
        for name in methods:
            ts = times[(name, k)]
            med = statistics.median(ts)
            ratio = med / ref
            key = name.split()[-1]
            bar = BARS.get(key)
            bar_s = f"{bar:.1f}x" if bar else ""
            ok = ("yes" if ratio <= bar else "NO") if bar else ""
            lines.append(
                f"| {name} | {k} | {n_out[(name, k)]} | {med:.2f} | {min(ts):.2f} | "
                f"{ratio:.2f}x | {bar_s} | {ok} |"
            )
        if k in exact:
            dt, n = exact[k]
            lines.append(
                f"| depthkey ers, exact (micro_size=1) | {k} | {n} | {dt:.2f} | {dt:.2f} | "
                f"{dt / ref:.2f}x | | |"
            )
    table = "\n".join(lines) + "\n"
    print(table)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
