"""Speed (and boundary recall) of depthkey's SLIC and SEEDS against the reference libraries.

At 1920x1080 and ~2,000 / ~14,000 superpixels it times, in one process with
``time.perf_counter`` (best of ``--repeat`` / ``--repeat-fast`` runs after a warm-up run):

* ``depthkey slic``   -- ``depthkey.superpixels.slic`` on the precomputed L*a*b* image
  (``lab=``), and end-to-end from scene-linear RGB (its L*a*b* conversion included);
* ``skimage slic``    -- ``skimage.segmentation.slic`` on the *same* L*a*b* image
  (``convert2lab=False``, ``start_label=0``, ``enforce_connectivity=True``, same
  ``n_segments`` and ``max_num_iter``; ``compactness`` rescaled because scikit-image
  first rescales its input to [0, 1], so both weigh colour against space alike);
* ``depthkey seeds``  -- ``depthkey.superpixels.seeds`` (OpenCV SEEDS + connectivity) on
  the L*a*b* image (``lab=``), so it includes validation, building OpenCV's float32
  [0, 1] input from L*a*b* and the connectivity post-step;
  By default the frame is cut into one horizontal band per numba thread, SEEDS running
  on the bands at once (OpenCV's SEEDS is single-threaded); ``tiles=1`` is one band.
* ``opencv seeds``    -- ``cv2.ximgproc.createSuperpixelSEEDS`` + ``iterate`` + ``getLabels``
  alone with the same parameters (raw labels, which may hold a few disconnected
  fragments), twice: the bare call on the input prepared beforehand (the strictest
  reference: it pays nothing for its input), and "from Lab", building that input from the
  same L*a*b* image first (with the wrapper's own conversion), as depthkey's wrapper must.
  The speed-up column compares depthkey's wrapper with the first, the "vs opencv from
  Lab" row with the second.

Boundary recall (tolerance 2 px) and achievable segmentation accuracy (ASA) are measured
against the known region boundaries of the test image: a collage of the scikit-image
sample photographs cut along a seeded Voronoi partition of the frame (``--image`` takes
any 8-bit sRGB picture instead, recall then omitted). Prints a markdown table.

Timing is interleaved (round-robin between the methods compared), so that the changing
load of a shared machine affects both sides alike; numba's OpenMP pool waits passively
(``OMP_WAIT_POLICY=PASSIVE``, see ``--omp-wait-policy``). ``CPU`` is the process time of
the best run (all threads): CPU ~ 2x wall means both numba threads worked, CPU ~ wall
that the second core was busy with another process.

Usage::

    .venv/bin/python benchmarks/bench_superpixels_speed.py [--repeat 3] [--iters 10]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

W, H = 1920, 1080


def srgb_to_linear(x):
    x = np.asarray(x, dtype=np.float32)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def collage(seed: int = 0, n_regions: int = 14):
    """(H, W, 3) float32 scene-linear collage of photographs and its (H, W) region map."""
    import cv2
    import skimage.data as data

    rng = np.random.default_rng(seed)
    photos = [data.astronaut(), data.coffee(), data.chelsea(), data.rocket(),
              data.motorcycle_left() if hasattr(data, "motorcycle_left") else data.astronaut(),
              data.hubble_deep_field(), data.immunohistochemistry(), data.retina()]
    photos = [p[..., :3] for p in photos]
    pts = np.column_stack([rng.uniform(0, W, n_regions), rng.uniform(0, H, n_regions)])
    yy, xx = np.mgrid[0:H, 0:W]
    d = (xx[None] - pts[:, 0, None, None]) ** 2 + (yy[None] - pts[:, 1, None, None]) ** 2
    regions = np.argmin(d, axis=0).astype(np.int32)
    out = np.empty((H, W, 3), dtype=np.float32)
    for r in range(n_regions):
        p = photos[r % len(photos)]
        scale = rng.uniform(1.0, 2.0)
        big = cv2.resize(p, (int(W * scale), int(H * scale)), interpolation=cv2.INTER_AREA
                         if scale < 1 else cv2.INTER_CUBIC)
        oy = rng.integers(0, big.shape[0] - H + 1)
        ox = rng.integers(0, big.shape[1] - W + 1)
        crop = big[oy:oy + H, ox:ox + W]
        m = regions == r
        out[m] = srgb_to_linear(crop[m] / 255.0)
    out += rng.normal(0.0, 0.002, out.shape).astype(np.float32)  # mild sensor noise
    return out, regions


def boundaries(labels):
    b = np.zeros(labels.shape, dtype=bool)
    b[:, :-1] |= labels[:, :-1] != labels[:, 1:]
    b[:-1, :] |= labels[:-1, :] != labels[1:, :]
    return b


def boundary_recall(labels, gt, tol: int = 2):
    """Fraction of ground-truth boundary pixels within ``tol`` px (Chebyshev) of a
    superpixel boundary."""
    import cv2

    sb = boundaries(labels).astype(np.uint8)
    sb = cv2.dilate(sb, np.ones((2 * tol + 1, 2 * tol + 1), np.uint8))
    gb = boundaries(gt)
    return float(sb[gb].mean())


def asa(labels, gt):
    """Achievable segmentation accuracy: fraction of pixels in the majority GT region of
    their superpixel (1 = no superpixel straddles a GT boundary)."""
    n_gt = int(gt.max()) + 1
    pair = labels.astype(np.int64).ravel() * n_gt + gt.ravel()
    counts = np.bincount(pair, minlength=(int(labels.max()) + 1) * n_gt)
    return float(counts.reshape(-1, n_gt).max(axis=1).sum() / gt.size)


def _time_into(best, i, fn):
    """Run ``fn`` once; keep (wall time, process CPU time, result) in ``best[i]`` if faster."""
    c = time.process_time()
    t = time.perf_counter()
    out = fn()
    t = time.perf_counter() - t
    c = time.process_time() - c
    if t < best[i][0]:
        best[i] = (t, c, out)


def best_times(fns, repeats):
    """Like :func:`best_time` for several functions, run interleaved (round-robin) so
    that changing load on the machine affects them alike."""
    for fn in fns:
        fn()  # warm-up
    best = [(np.inf, np.nan, None) for _ in fns]
    for rnd in range(max(repeats)):
        for i, fn in enumerate(fns):
            if rnd >= repeats[i]:
                continue
            _time_into(best, i, fn)
    return best


def best_time(fn, repeat):
    """(best wall time, its process CPU time, result) over ``repeat`` runs after a
    warm-up run (numba compilation / caches)."""
    return best_times([fn], [repeat])[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs of the references")
    ap.add_argument("--repeat-fast", type=int, default=15,
                    help="runs of depthkey's SLIC (cheap; more runs, so that the best of "
                         "them is less at the mercy of other processes on the machine)")
    ap.add_argument("--seed", type=int, default=0, help="collage seed")
    ap.add_argument("--out", type=str, default=None,
                    help="also write the table to this markdown file")
    ap.add_argument("--iters", type=int, default=10, help="SLIC k-means iterations (both)")
    ap.add_argument("--compactness", type=float, default=10.0, help="SLIC m (L*a*b* units)")
    ap.add_argument("--segments", type=int, nargs="+", default=[2000, 14000])
    ap.add_argument("--image", type=str, default=None, help="8-bit sRGB image instead")
    ap.add_argument("--no-skimage", action="store_true", help="skip scikit-image (slow)")
    ap.add_argument("--omp-wait-policy", default="PASSIVE",
                    help="OMP_WAIT_POLICY for numba's OpenMP pool unless already set in "
                         "the environment (PASSIVE: on a shared machine a spinning main "
                         "thread can starve its own worker; 'default' leaves it unset)")
    args = ap.parse_args(argv)
    if args.omp_wait_policy.lower() != "default":
        if "numba" in sys.modules:
            print("warning: numba already imported, --omp-wait-policy has no effect")
        os.environ.setdefault("OMP_WAIT_POLICY", args.omp_wait_policy)

    import cv2
    from skimage.segmentation import slic as sk_slic

    from depthkey.superpixels import seeds as dk_seeds_mod
    from depthkey.superpixels import slic as dk_slic_mod
    from depthkey.superpixels._common import image_to_lab

    if args.image:
        import skimage.io
        pic = skimage.io.imread(args.image)[..., :3]
        rgb = srgb_to_linear(cv2.resize(pic, (W, H), interpolation=cv2.INTER_AREA) / 255.0)
        gt = None
    else:
        rgb, gt = collage(seed=args.seed)
    lab = image_to_lab(rgb)
    lab_range = float(lab.max() - lab.min())

    rows = []
    for k in args.segments:
        t_lab = best_time(lambda: image_to_lab(rgb), args.repeat)

        def dk_lab():
            return dk_slic_mod.slic(rgb, n_segments=k, compactness=args.compactness,
                                    max_num_iter=args.iters, lab=lab)

        def dk_rgb():
            return dk_slic_mod.slic(rgb, n_segments=k, compactness=args.compactness,
                                    max_num_iter=args.iters)

        def sk():
            return sk_slic(lab, n_segments=k, compactness=args.compactness / lab_range,
                           max_num_iter=args.iters, convert2lab=False, start_label=0,
                           enforce_connectivity=True, channel_axis=-1)

        if args.no_skimage:
            t_dk, t_dk_rgb = best_times([dk_lab, dk_rgb], [args.repeat_fast] * 2)
            t_sk = (float("nan"), float("nan"), None)
        else:
            # interleaved: each round runs ours several times, then skimage once
            t_dk, t_dk_rgb, t_sk = _fast_and_slow(
                [dk_lab, dk_rgb], sk, args.repeat, max(1, args.repeat_fast // args.repeat))
        # OpenCV alone: the same levels and request as depthkey's wrapper, on the input
        # OpenCV needs (float32 [0, 1]^3): (a) bare, on the image prepared beforehand
        # (the call alone, the strictest reference); (b) from the same L*a*b* image that
        # depthkey's wrapper gets, so that both sides pay for building OpenCV's input
        # (with the wrapper's own conversion, the fastest one at hand)
        levels, request = dk_seeds_mod._choose_levels(k, W, H, None)
        unit, _ = dk_seeds_mod._lab_to_unit(lab)

        def cv_call(img):
            return dk_seeds_mod._opencv_seeds(img, request, num_levels=levels, prior=2,
                                              histogram_bins=5, iterations=4,
                                              double_step=False)

        t_ds, t_ds1, t_cv, t_cv_lab = best_times(
            [lambda: dk_seeds_mod.seeds(rgb, n_segments=k, lab=lab),
             lambda: dk_seeds_mod.seeds(rgb, n_segments=k, lab=lab, tiles=1),
             lambda: cv_call(unit),
             lambda: cv_call(dk_seeds_mod._lab_to_unit(lab)[0])],
            [args.repeat] * 4)

        rows.append((k, "depthkey slic (Lab given)", t_dk, t_sk))
        rows.append((k, "depthkey slic (from RGB)", t_dk_rgb, t_sk))
        rows.append((k, "skimage slic (Lab given)", t_sk, t_sk))
        rows.append((k, "depthkey seeds (Lab given; default: bands in parallel)", t_ds, t_cv))
        rows.append((k, "depthkey seeds vs opencv from Lab", t_ds, t_cv_lab))
        rows.append((k, "depthkey seeds, one band (tiles=1, Lab given)", t_ds1, t_cv))
        rows.append((k, "opencv seeds (bare call, input prepared)", t_cv, t_cv))
        rows.append((k, "opencv seeds (from Lab: input built + call)", t_cv_lab, t_cv_lab))
        rows.append((k, "(rgb_to_lab alone)", t_lab[:2] + (None,), None))

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        f"1920x1080, {args.iters} SLIC iterations, m = {args.compactness}, best of "
        f"{args.repeat} (references, seeds) / {args.repeat_fast} (depthkey slic) runs "
        f"(wall, perf_counter; CPU = process time of that run, all threads), numba "
        f"threads = {_threads()}, load average {load:.2f}",
        "",
        "| n_segments | method | wall (ms) | CPU (ms) | segments | boundary recall (2 px) "
        "| ASA | speed-up vs reference (wall) |",
        "|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for k, name, (t, c, lbl), ref in rows:
        nseg = "" if lbl is None or "from RGB" in name or " vs " in name \
            else str(int(lbl.max()) + 1)
        br = "" if (gt is None or not nseg) else f"{boundary_recall(lbl, gt):.3f}"
        ac = "" if (gt is None or not nseg) else f"{asa(lbl, gt):.4f}"
        ratio = "" if ref is None or not np.isfinite(ref[0]) else ref[0] / t
        if ratio != "":  # two decimals near 1 (SEEDS' bar is "no slower")
            ratio = f"{ratio:.2f}x" if ratio < 10 else f"{ratio:.1f}x"
        lines.append(f"| {k} | {name} | {t * 1000:.1f} | {c * 1000:.1f} | {nseg} | {br} "
                     f"| {ac} | {ratio} |")
    text = "\n".join(lines)
    text += (f"\n\nOMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(unset)')}; "
             f"{os.cpu_count()} CPUs")
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


def _fast_and_slow(fast_fns, slow_fn, repeat, per_slow):
    """Round-robin: each round runs every fast function ``per_slow`` times, then the slow
    one once; best wall time (with its CPU time and result) of each."""
    for fn in fast_fns + [slow_fn]:
        fn()  # warm-up
    best = [(np.inf, np.nan, None) for _ in range(len(fast_fns) + 1)]
    for _ in range(repeat):
        for i, fn in enumerate(fast_fns + [slow_fn]):
            for _ in range(per_slow if i < len(fast_fns) else 1):
                _time_into(best, i, fn)
    return best


def _threads():
    import numba

    return numba.get_num_threads()


if __name__ == "__main__":
    main()
