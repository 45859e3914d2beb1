"""Quality and speed of the superpixel ML upscaler (issue 5) against the plain paper method.

Quality (the scenes and metrics of ``depthkey bench``: :func:`depthkey.bench.load_scenes`,
:func:`depthkey.bench.scene_nadec`, the same RMSE-smooth and flying-pixel measures)
    * every comparison upscaler of :data:`depthkey.upscale.UPSCALE_METHODS`;
    * ``paper``: the plain method of Hach et al. 2016 (``**PAPER``: every extension off);
    * each extension switched on alone on top of the paper (``+native``, ``+nearest``,
      ``+reject``, ``+neighbours``, ``+plane``, ``+graph``, ``+split``, ``+edges``, ``+thin``,
      ``+snap``, ``+coverage``, ``+gaps``, ``+alpha``);
    * ``default`` (the recommended setting: every extension on; ``ambiguous="auto"`` does not
      split bimodal superpixels at the default count), ``default+split`` (the default with
      ``ambiguous="split"``), ``default-thin`` (the default without the thin-structure
      correction), ``default-snap`` (without the snap of in-between superpixels),
      ``default-coverage`` (without the footprints' coverage check), ``default-gaps`` (without
      opening the gaps the footprints' readings ask for), ``default-colour`` (the graph's
      smoothing without its colour term, ``graph_colour=False``), ``default-alpha`` (without
      the edge alpha, ``edge_alpha=None``), ``preview`` (``preview=True``) and
      ``preview+coverage`` (the preview with the coverage check it leaves out); every
      superpixel row gets the ToF's confidence, as the
      pipeline gives it a plate's;
    * the *superpixel oracle*: the default segmentation with the ground-truth median per
      superpixel (the NADEC no per-superpixel estimator on that segmentation can beat);
    * two floors: the ground truth itself scored by NADEC (the metric's own floor, since its
      3-sigma intervals come from the bicubic base, not from the truth), and the flying-pixel
      rate of the ground truth plus Gaussian noise of the method's own smooth-surface RMSE
      (what "no flying pixels beyond the noise" can mean);
    * where the default's NADEC failures lie (the first pixel outside the object, and whether its
      colour is the object's; farther than 3 px) and its orphan rate per scene.
    Primary scenes: the sample plate and Middlebury with simulated ToF (x8, x16); the
    provided noisy inputs (block means of the ground truth in disparity plus noise: mixed at the
    edges linearly, not as phasors) are reported separately. ``--seeds`` adds the
    simulated scenes re-captured with other noise seeds (a check that the settings were not
    tuned to one noise realisation). ``--check-seeds`` adds captures with seeds that no setting
    was chosen on (:data:`CHECK_SEEDS`): the comparisons, the default and the preview on them,
    with the bars' differences as paired means and their standard errors over the captures.

Speed (1920x1080 RGB + 160x90 ToF of the sample plate, in memory, this machine)
    * reference: a plain implementation of the paper -- scikit-image SLIC
      (``skimage.segmentation.slic``, same ``n_segments``, default iterations), the bicubic
      base, and the numpy histogram mode per superpixel (``np.bincount`` of label x bin);
    * ours: ``upscale(..., method="superpixel")`` full (default) and ``preview=True``, and the
      paper's estimator on our SLIC; a per-stage breakdown (L*a*b*, SLIC, the rest);
    * timed interleaved (round robin, best and median of ``--repeat`` rounds after a warm-up),
      so that the load of the shared machine hits all alike;
    * peak memory of one frame: ``resource.getrusage`` (max RSS) in a fresh subprocess,
      before and after the upscale.

Writes ``benchmarks/results/superpixel_upscale.md`` and ``superpixel_upscale.png``.

Usage::

    .venv/bin/python benchmarks/bench_superpixel_upscale.py [--repeat 9] [--seeds 11 12]
        [--check-seeds 21 22 23 24] [--quick]
    .venv/bin/python benchmarks/bench_superpixel_upscale.py --speed-only [--repeat 9] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from depthkey import bench  # noqa: E402
from depthkey.key import key_depth  # noqa: E402
from depthkey.metrics import flying_pixel_rate, nadec  # noqa: E402
from depthkey.upscale import UPSCALE_METHODS, upscale  # noqa: E402
from depthkey.upscale.superpixel import ITERATIONS, PAPER, PREVIEW, SPLIT_FOOTPRINTS  # noqa: E402

VARIANTS = {
    "paper": dict(PAPER),
    "+native": dict(PAPER, votes="native"),
    "+nearest": dict(PAPER, votes="nearest"),
    "+reject": dict(PAPER, reject_flying=True),
    "+neighbours": dict(PAPER, neighbours=0.5),
    "+plane": dict(PAPER, surface="plane"),
    "+graph": dict(PAPER, surface="graph"),
    "+split": dict(PAPER, ambiguous="split"),
    "+edges": dict(PAPER, refine_edges=2),
    "+thin": dict(PAPER, thin=True),
    "+snap": dict(PAPER, snap=True),
    "+coverage": dict(PAPER, coverage=True),
    "+gaps": dict(PAPER, gaps=True),
    "+alpha": dict(PAPER, edge_alpha=0.5),
    "default": {},
    "default-thin": dict(thin=False),
    "default-snap": dict(snap=False),
    "default-coverage": dict(coverage=False),
    "default-gaps": dict(gaps=False),
    "default-colour": dict(graph_colour=False),
    "default-alpha": dict(edge_alpha=None),
    "default+split": dict(ambiguous="split"),
    "preview": dict(preview=True),
    "preview+coverage": dict(preview=True, coverage=True),
}
#: The rows also evaluated on the re-simulated captures.
SEED_VARIANTS = ("paper", "default", "default-thin", "default-snap", "default-coverage", "default-gaps",
                 "default-colour", "default-alpha", "default+split", "preview", "preview+coverage")

#: The comparison methods also run on the re-simulated and the check captures.
CAPTURE_METHODS = ("bicubic", "gf2", "fbs", "fgs", "wmf", "sdis")
#: Noise seeds of the check captures. No setting of the upscaler was chosen looking at them:
#: they were first evaluated on 2026-12-15, after the last setting had been fixed. The rows
#: measured on them besides :data:`CAPTURE_METHODS`.
CHECK_SEEDS = (21, 22, 23, 24)
CHECK_VARIANTS = ("default", "preview")

#: The depth key of the sample plate measured against the ground truth's: the demo's range.
KEY_RANGE = dict(near=1.2, far=2.05)


def key_error(scene, depth):
    """Share of pixels whose hard depth key (``KEY_RANGE``) differs from the ground truth's
    (sample plates only, NaN for other scenes: their depth ranges have no single key)."""
    if not scene.name.startswith("sample"):
        return float("nan")
    return float(np.mean(key_depth(depth, **KEY_RANGE) != key_depth(np.nan_to_num(scene.gt), **KEY_RANGE)))


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- quality


def resimulate(scenes, seeds):
    """The simulated scenes re-captured with other noise seeds (same geometry, new noise)."""
    from depthkey.sim import simulate_tof

    cam = json.loads((REPO / "samples" / "studio.1001.camera.json").read_text())
    out = []
    for s in scenes:
        if "-noisy-" in s.name:
            continue
        for seed in seeds:
            if s.name.startswith("sample"):
                cap = simulate_tof(np.nan_to_num(s.gt), s.rgb, tof_size=(160, 90),
                                   rgb_intrinsics=np.array(cam["rgbIntrinsics"]), seed=seed)
            else:
                f = s.rgb.shape[1] // s.grid.shape[1]
                H, W = s.gt.shape
                cap = simulate_tof(s.gt, s.rgb, tof_size=(W // f, H // f), seed=seed)
            out.append(bench.Scene(f"{s.name}-s{seed}", s.rgb, cap.depth, s.gt, s.mask, confidence=cap.confidence).finish())
    return out


def recaptured(primary, seeds, methods, variants, what):
    """:func:`evaluate` on the primary scenes re-simulated with ``seeds``: ``(rows, names)``."""
    log(f"quality: {what}, seeds {list(seeds)}")
    extra = resimulate(primary, seeds)
    return evaluate(extra, methods, variants), [s.name for s in extra]


def evaluate(scenes, methods, variants):
    """rows[name][scene] = (nadec, rmse, rmse_smooth, flying, seconds, orphan, key error)."""
    rows = {}
    jobs = [(m, m, {}) for m in methods] + [(v, "superpixel", kw) for v, kw in variants.items()]
    for name, method, kw in jobs:
        rows[name] = {}
        for s in scenes:
            t0 = time.perf_counter()
            # the ToF's confidence goes to the superpixel upscaler, as the pipeline gives it a plate's
            extra = {"confidence": s.confidence} if method == "superpixel" else {}
            d = upscale(s.rgb, s.grid, method=method, **kw, **extra)
            dt = time.perf_counter() - t0
            r = bench._evaluate(s, d, name, dt)
            rows[name][s.name] = (r.nadec, r.rmse, r.rmse_smooth, r.flying, dt, r.orphan, key_error(s, d))
        m = np.mean([v[0] for v in rows[name].values()])
        log(f"  {name:12s} mean NADEC {100 * m:6.3f} %")
    return rows


def oracle(scene, labels):
    """The best depth any per-superpixel estimator can give with the default segmentation.

    Every superpixel of ``labels`` (those of ``upscale(..., method="superpixel")``) gets the median
    of the ground truth under it: what remains wrong is where the superpixels cross depth edges.
    """
    from scipy import ndimage

    ok = np.isfinite(scene.gt)
    n = int(labels.max()) + 1
    med = ndimage.median(np.where(ok, scene.gt, 0.0), labels=np.where(ok, labels, -1), index=np.arange(n))
    return np.nan_to_num(np.asarray(med, np.float32))[labels]


def failure_sites(scene, depth):
    """Where NADEC counts a depth false, by distance to the object mask's boundary.

    Returns the number of false pixels over the scene's patches and the shares of them (a) in the
    first pixel outside the object, (b) of those, the ones whose colour is nearer the object's
    (the projection of the pixel's RGB on the line from the local background mean to the local
    object mean, both taken 3-6 px from the boundary in a 15 px window, is above 1/2: a colour
    method puts them on the object), (c) farther than 3 px.
    """
    from scipy import ndimage

    m = scene.mask
    sd = np.where(m, -np.round(ndimage.distance_transform_edt(m)), np.round(ndimage.distance_transform_edt(~m)))
    rgb = scene.rgb.astype(np.float64)

    def local_mean(ring):
        den = np.maximum(ndimage.uniform_filter(ring.astype(np.float64), 15), 1e-9)
        return np.stack([ndimage.uniform_filter(rgb[..., c] * ring, 15) / den for c in range(3)], -1)

    obj, bg = local_mean((sd <= -3) & (sd >= -6)), local_mean((sd >= 3) & (sd <= 6))
    d = obj - bg
    alpha = ((rgb - bg) * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12)
    bad = np.zeros(m.shape, bool)
    for y0, y1, x0, x1 in scene.patches:
        bad[y0:y1, x0:x1] |= nadec(depth, m, scene.base, patch=(y0, y1, x0, x1), return_map=True)[1]
    n = int(bad.sum())
    if n == 0:
        return 0, np.nan, np.nan, np.nan
    out1 = bad & (sd == 1)
    n1 = int(out1.sum())
    return n, n1 / n, float(np.mean(alpha[out1] > 0.5)) if n1 else np.nan, int((bad & (np.abs(sd) > 3)).sum()) / n


def floors(scenes, rmse_smooth_by_scene):
    """Per scene: GT NADEC, GT flying, GT + noise flying and orphan, the superpixel oracle's NADEC,
    and where the default's NADEC failures lie (:func:`failure_sites`)."""
    out = {}
    for s in scenes:
        f = int(round(s.rgb.shape[1] / s.grid.shape[1]))
        gt = np.nan_to_num(s.gt)
        rng = np.random.default_rng(0)
        noisy = s.gt + rng.normal(0, rmse_smooth_by_scene[s.name], s.gt.shape).astype(np.float32)
        fly = flying_pixel_rate(noisy, s.gt, edge_width=f, noise=0.05, noise_relative=0.0)
        fly_gt = flying_pixel_rate(s.gt, s.gt, edge_width=f, noise=0.05, noise_relative=0.0)
        orphan = flying_pixel_rate(noisy, s.gt, edge_width=f, noise=0.05, rule="orphan")
        depth, labels = upscale(s.rgb, s.grid, method="superpixel", return_labels=True, confidence=s.confidence)
        out[s.name] = (bench.scene_nadec(s, gt), fly_gt, fly, orphan, bench.scene_nadec(s, oracle(s, labels)),
                       failure_sites(s, depth))
    return out


def sites_text(fl, rows, names):
    """The paragraph under the per-scene floors: where the default's failures are."""
    mid = [n for n in names if not n.startswith("sample-")]
    if not mid:
        return ""
    tot = sum(fl[n][5][0] for n in mid)
    out1 = sum(fl[n][5][0] * fl[n][5][1] for n in mid if fl[n][5][0])
    col = sum(fl[n][5][0] * fl[n][5][1] * fl[n][5][2] for n in mid if fl[n][5][0] and fl[n][5][1])
    far = sum(fl[n][5][0] * fl[n][5][3] for n in mid if fl[n][5][0])
    orph = [rows["default"][n][5] for n in names]
    worst = names[int(np.argmax(orph))]
    return (
        f"Where the default fails. On the Middlebury scenes, {100 * out1 / max(tot, 1):.0f} % of its NADEC failures "
        f"({out1:.0f} of {tot} pixels) are the first pixel outside the object, and {100 * col / max(out1, 1):.0f} % of "
        "those have the object's colour (nearer the local object mean than the background's): there the ground "
        "truth's boundary lies a pixel inside the colour edge, and an upscaler that puts depth edges on colour "
        f"edges counts them false. Another {100 * far / max(tot, 1):.0f} % lie more than 3 px from the boundary: small "
        "regions whose colour matches the other side (the blob of a third surface, dark corners). "
        f"The orphans are not spread evenly: `{worst}` holds {100 * max(orph):.2f} % of its edge band, "
        f"{100 * max(orph) / max(sum(orph), 1e-12):.0f} % of the scenes' sum; on the sample plate they are the "
        "gaps between the hand's sticks, where every ToF sample mixes stick and backdrop (the snap, `snap=True`, "
        "moves the gap superpixels whose colour clearly matches the backdrop's; compare `default-snap`), and what "
        "the thin-structure correction (`thin=True`) leaves of the backdrop behind the hair strands: patches next to the head and "
        "between strands where the samples' pull is too even for the regression to see (compare `default-thin`)."
    )


def mean_of(rows, name, names, k):
    return float(np.nanmean([rows[name][n][k] for n in names]))


def verdict(cond):
    """A bar's verdict cell."""
    return "**met**" if cond else "**not met**"


def paired(rows, a, b, names, k):
    """Mean and standard error over the scenes ``names`` of ``rows[a] - rows[b]`` in column ``k``
    (NaN entries left out)."""
    d = np.array([rows[a][n][k] - rows[b][n][k] for n in names], float)
    d = d[np.isfinite(d)]
    se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
    return float(d.mean()), se


def geometry(name):
    """The scene a capture was re-simulated from: ``art-sim-x8-s21`` -> ``art-sim-x8`` (a name
    without a seed suffix is its own)."""
    import re

    return re.sub(r"-s\d+$", "", name)


def nadec_bars(rows, names, comparisons):
    """Mean NADEC of the default and of bicubic over ``names``, the comparison with the lowest
    mean and that mean: ``(ours, bicubic, best, best_nadec)``."""
    best = min(comparisons, key=lambda m: mean_of(rows, m, names, 0))
    return (mean_of(rows, "default", names, 0), mean_of(rows, "bicubic", names, 0), best,
            mean_of(rows, best, names, 0))


def check_section(rows, names, comparisons, seeds):
    """Markdown of the check captures: the bars on them (paired differences with standard
    errors over the captures) and every row's means, per scene averaged over the seeds."""
    ours, bic, best, best_nadec = nadec_bars(rows, names, comparisons)
    prev = mean_of(rows, "preview", names, 0)
    best_sm = min(comparisons, key=lambda m: mean_of(rows, m, names, 2))
    d_bic, se_bic = paired(rows, "default", "bicubic", names, 0)
    d_best, se_best = paired(rows, "default", best, names, 0)
    d_sm, se_sm = paired(rows, "default", best_sm, names, 2)
    d_prev, se_prev = paired(rows, "preview", "default", names, 0)
    orphan = mean_of(rows, "default", names, 5)

    geos = list(dict.fromkeys(geometry(n) for n in names))
    keyed = [n for n in names if n.startswith("sample")]
    lines = [
        f"## Check captures (noise seeds {', '.join(map(str, seeds))})",
        "",
        f"The simulated scenes captured again with noise seeds that no setting of the upscaler was chosen on "
        f"({len(names)} captures). Differences are paired, capture by capture: mean +- standard error over the "
        "captures (the spread of one noise realisation against another, on the same geometry).",
        "",
        "| bar, on the check captures | measured | |",
        "|---|---|---|",
        f"| NADEC >= 60 % below bicubic | {100 * ours:.3f} % vs {100 * bic:.3f} %: {100 * (1 - ours / bic):.0f} % below "
        f"(default - bicubic {100 * d_bic:+.3f} +- {100 * se_bic:.3f} points) | {verdict(ours <= 0.4 * bic)} |",
        f"| NADEC below every comparison method | best comparison `{best}` {100 * best_nadec:.3f} % "
        f"(default - {best} {100 * d_best:+.3f} +- {100 * se_best:.3f} points) | {verdict(ours < best_nadec)} |",
        f"| RMSE smooth <= best comparison | {100 * mean_of(rows, 'default', names, 2):.2f} cm vs `{best_sm}` "
        f"{100 * mean_of(rows, best_sm, names, 2):.2f} cm (default - {best_sm} {100 * d_sm:+.2f} +- {100 * se_sm:.2f} cm) "
        f"| {verdict(mean_of(rows, 'default', names, 2) <= mean_of(rows, best_sm, names, 2))} |",
        f"| no flying pixels beyond the noise (orphan rule) | {100 * orphan:.2f} % (bicubic "
        f"{100 * mean_of(rows, 'bicubic', names, 5):.2f} %; the ground truth + noise scores 0 on the primary scenes) "
        f"| {verdict(orphan <= 0.001)} |",
        f"| preview NADEC within 20 % of full | {100 * prev:.3f} % vs {100 * ours:.3f} % ({100 * (prev / ours - 1):+.0f} %; "
        f"preview - default {100 * d_prev:+.3f} +- {100 * se_prev:.3f} points) | {verdict(prev <= 1.2 * ours)} |",
        "",
        "NADEC in % per scene, the mean over its captures (lowest in bold), then the means over all captures; "
        "default - row = the paired difference in NADEC points.",
        "",
        "| method | " + " | ".join(geos) + " | mean NADEC % | default - row | RMSE smooth cm | orphan % |"
        + (" key err % |" if keyed else ""),
        "|" + "---|" * (len(geos) + 5 + bool(keyed)),
    ]
    order = list(comparisons) + [v for v in CHECK_VARIANTS if v in rows]
    per = {m: {g: float(np.mean([rows[m][n][0] for n in names if geometry(n) == g])) for g in geos} for m in order}
    low = {g: min(per[m][g] for m in order) for g in geos}
    for m in order:
        cells = [f"**{100 * per[m][g]:.2f}**" if per[m][g] == low[g] else f"{100 * per[m][g]:.2f}" for g in geos]
        diff = "" if m == "default" else "{:+.3f} +- {:.3f}".format(*(100 * v for v in paired(rows, "default", m, names, 0)))
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {100 * mean_of(rows, m, names, 0):.3f} | {diff} "
                     f"| {100 * mean_of(rows, m, names, 2):.2f} | {100 * mean_of(rows, m, names, 5):.2f} |"
                     + (f" {100 * mean_of(rows, m, keyed, 6):.3f} |" if keyed else ""))
    spread = {g: [rows["default"][n][0] for n in names if geometry(n) == g] for g in geos}
    lines += ["", "The default's NADEC from one capture to the next, per scene (lowest - highest, %): "
              + ", ".join(f"{g} {100 * min(v):.2f}-{100 * max(v):.2f}" for g, v in spread.items()) + "."]
    return "\n".join(lines)


def quality_table(rows, names, comparisons, variants):
    keyed = [n for n in names if n.startswith("sample")]
    head = ("| method | " + " | ".join(names) + " | mean NADEC % | RMSE cm | RMSE smooth cm | flying % | orphan % |"
            + (" key err % |" if keyed else ""))
    lines = [head, "|" + "---|" * (len(names) + 6 + bool(keyed))]
    best = {n: min(rows[m][n][0] for m in list(comparisons) + list(variants)) for n in names}
    for m in list(comparisons) + list(variants):
        cells = []
        for n in names:
            v = 100 * rows[m][n][0]
            cells.append(f"**{v:.2f}**" if rows[m][n][0] == best[n] else f"{v:.2f}")
        lines.append(
            f"| {m} | " + " | ".join(cells)
            + f" | {100 * mean_of(rows, m, names, 0):.3f} | {100 * mean_of(rows, m, names, 1):.2f}"
            + f" | {100 * mean_of(rows, m, names, 2):.2f} | {100 * mean_of(rows, m, names, 3):.1f}"
            + f" | {100 * mean_of(rows, m, names, 5):.2f} |"
            + (f" {100 * mean_of(rows, m, keyed, 6):.3f} |" if keyed else "")
        )
    return "\n".join(lines)


# ----------------------------------------------------------------------------- speed


def paper_reference(rgb, grid, n_segments):
    """The paper, plainly: scikit-image SLIC + bicubic base + numpy histogram mode per superpixel."""
    from skimage.segmentation import slic

    labels = slic(rgb, n_segments=n_segments, start_label=0)
    base = upscale(rgb, grid, method="bicubic")
    n = int(labels.max()) + 1
    bins = 256
    ok = np.isfinite(base)
    lo, hi = float(base[ok].min()), float(base[ok].max())
    b = np.clip(((base - lo) * (bins / (hi - lo))).astype(np.int64), 0, bins - 1)
    lab = labels.ravel()[ok.ravel()]
    bb = b.ravel()[ok.ravel()]
    vv = base.ravel()[ok.ravel()]
    hist = np.bincount(lab * bins + bb, minlength=n * bins).reshape(n, bins)
    mode = hist.argmax(axis=1)
    sel = bb == mode[lab]
    est = np.bincount(lab[sel], vv[sel], minlength=n) / np.maximum(np.bincount(lab[sel], minlength=n), 1)
    return est.astype(np.float32)[labels]


def timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def speed(rgb, grid, conf, repeat):
    from depthkey.superpixels import segment
    from depthkey.upscale.superpixel import fast_lab

    n = grid.size
    cases = {
        "reference (skimage SLIC + numpy mode)": lambda: paper_reference(rgb, grid, n),
        "ours, full (default)": lambda: upscale(rgb, grid, method="superpixel", confidence=conf),
        "ours, preview (preview=True)": lambda: upscale(rgb, grid, method="superpixel", preview=True, confidence=conf),
        "ours, paper estimator (**PAPER, our SLIC)": lambda: upscale(rgb, grid, method="superpixel", **PAPER),
    }
    _, lab = fast_lab(rgb)
    labels = segment(rgb, n_segments=n, lab=lab, max_num_iter=ITERATIONS["slic"])
    small_h, lab_h = fast_lab(rgb, scale=PREVIEW["scale"])
    stages = {
        "L*a*b* (fast_lab, full res)": lambda: fast_lab(rgb),
        f"SLIC full res, {ITERATIONS['slic']} iterations (lab given)": lambda: segment(
            rgb, n_segments=n, lab=lab, max_num_iter=ITERATIONS["slic"]),
        "per-superpixel code (labels given)": lambda: upscale(rgb, grid, method="superpixel", labels=labels,
                                                              confidence=conf),
        f"L*a*b* 1/{PREVIEW['scale']} res (preview)": lambda: fast_lab(rgb, scale=PREVIEW["scale"]),
        f"SLIC 1/{PREVIEW['scale']} res, {PREVIEW['iterations']} iteration(s)"
        + ("" if PREVIEW["connected"] else ", no connectivity step") + " (preview, lab given)":
            lambda: _slic_half(small_h, lab_h, n),
    }
    for fn in list(cases.values()) + list(stages.values()):
        fn()  # warm-up: numba compilation, caches
    times = {k: [] for k in list(cases) + list(stages)}
    for r in range(repeat):
        for k, fn in list(cases.items()) + list(stages.items()):
            times[k].append(timed(fn))
        log(f"  speed round {r + 1}/{repeat}: " + ", ".join(f"{v[-1]:.3f}" for v in times.values()))
    return times


def _slic_half(small, lab, n):
    """The preview's segmentation step alone: SLIC on the half-resolution L*a*b* as the
    preview runs it (its iterations, its connectivity setting)."""
    from depthkey.superpixels import segment

    return segment(small, n_segments=n, lab=lab, max_num_iter=PREVIEW["iterations"],
                   enforce_connectivity=PREVIEW["connected"])


MEMORY_CHILD = r"""
import sys, threading, time, numpy as np
sys.path.insert(0, {repo!r})
from depthkey.upscale import upscale

def rss():
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0

rgb = np.load({rgb!r})
grid = np.load({grid!r})
conf = np.load({conf!r})
upscale(rgb, grid, method="superpixel", confidence=conf, **{kw})  # compile / load kernels, first-touch pools
before = rss()
peak = [before]
done = []
def poll():
    while not done:
        peak[0] = max(peak[0], rss())
        time.sleep(0.0005)
t = threading.Thread(target=poll)
t.start()
d = upscale(rgb, grid, method="superpixel", confidence=conf, **{kw})
done.append(1)
t.join()
peak[0] = max(peak[0], rss())
print(before, peak[0])
"""


def memory(rgb, grid, conf, kw):
    """Resident memory (MB) of a fresh process holding the frame: before an upscale, and the peak
    during it (``/proc/self/status`` polled every 0.5 ms by a thread)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        fr, fg, fc = (os.path.join(tmp, f"{n}.npy") for n in ("rgb", "grid", "conf"))
        np.save(fr, rgb)
        np.save(fg, grid)
        np.save(fc, conf)
        code = MEMORY_CHILD.format(repo=str(REPO), rgb=fr, grid=fg, conf=fc, kw=repr(kw))
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    before, after = (float(v) for v in out.stdout.split())
    return before, after


# ----------------------------------------------------------------------------- report


def plot(path, rows, names, comparisons, variants, times, ref_key):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(17, 5))
    keys = list(comparisons) + list(variants)
    vals = [100 * mean_of(rows, k, names, 0) for k in keys]
    colours = ["0.6"] * len(comparisons) + ["tab:orange"] + ["tab:blue"] * (len(variants) - 3) + ["tab:green", "tab:olive"]
    ax[0].barh(keys, vals, color=colours)
    ax[0].invert_yaxis()
    ax[0].set_xlabel("NADEC %, mean over the primary scenes (lower is better)")
    ax[0].set_title("NADEC")
    sm = [100 * mean_of(rows, k, names, 2) for k in keys]
    fl = [100 * mean_of(rows, k, names, 5) for k in keys]
    ax[1].scatter(sm, fl, c=colours)
    for k, x, y in zip(keys, sm, fl):
        ax[1].annotate(k, (x, y), fontsize=7)
    ax[1].set_xlabel("RMSE on smooth surfaces (cm)")
    ax[1].set_ylabel("orphan (flying) pixels at GT edges (%)")
    ax[1].set_title("smoothness vs flying pixels")
    tk = [k for k in times if not k.startswith(("L*a*b*", "SLIC", "per-"))]
    best = [1000 * min(times[k]) for k in tk]
    ax[2].barh(tk, best, color=["0.6"] + ["tab:green", "tab:olive", "tab:orange"][: len(tk) - 1])
    ax[2].invert_yaxis()
    ax[2].set_xscale("log")
    ax[2].set_xlabel("ms per 1920x1080 frame (best of the rounds, log)")
    ref = min(times[ref_key])
    for i, (k, b) in enumerate(zip(tk, best)):
        ax[2].text(b, i, f" {b:.0f} ms ({ref * 1000 / b:.1f}x)", va="center", fontsize=8)
    ax[2].set_title("speed")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def speed_table(times, ref_key, repeat):
    """The speed section's lines (shared by the full report and ``--speed-only``)."""
    ref_t = min(times[ref_key])
    med = {k: float(np.median(v)) for k, v in times.items()}
    md = [
        f"Interleaved rounds ({repeat}), best and median per case; ratios to the reference of the same run.",
        "",
        "| case | best ms | median ms | speed-up (best) | speed-up (median) |",
        "|---|---|---|---|---|",
    ]
    for k, v in times.items():
        b, m = 1000 * min(v), 1000 * float(np.median(v))
        md.append(f"| {k} | {b:.1f} | {m:.1f} | {ref_t * 1000 / b:.1f}x | {med[ref_key] * 1000 / m:.1f}x |")
    return md


def speed_only(args, t_start) -> int:
    """``--speed-only``: the speed and memory bars on the sample plate, no quality scenes."""
    from depthkey.bench import load_sample

    sample = load_sample(str(REPO / "samples" / "studio.1001.exr"))
    log("speed")
    times = speed(sample.rgb, sample.grid, sample.confidence, args.repeat)
    ref_key = "reference (skimage SLIC + numpy mode)"
    log("memory")
    mem_full = memory(sample.rgb, sample.grid, sample.confidence, {})
    mem_prev = memory(sample.rgb, sample.grid, sample.confidence, {"preview": True})
    ref_t = min(times[ref_key])
    full_t = min(times["ours, full (default)"])
    prev_t = min(times["ours, preview (preview=True)"])
    med = {k: float(np.median(v)) for k, v in times.items()}

    md = [
        "# Superpixel ML upscaler (issue 5): speed only",
        "",
        f"Run {time.strftime('%Y-%m-%d %H:%M')} on {platform.machine()}, {os.cpu_count()} cores (shared), "
        f"{time.time() - t_start:.0f} s in all, by `benchmarks/bench_superpixel_upscale.py --speed-only` "
        f"(PREVIEW = {PREVIEW}).",
        "",
        "| bar | measured | |",
        "|---|---|---|",
        f"| full upscale >= 15x faster than the reference | {1000 * full_t:.0f} ms vs {1000 * ref_t:.0f} ms: "
        f"{ref_t / full_t:.1f}x (medians {med[ref_key] / med['ours, full (default)']:.1f}x) | {verdict(ref_t / full_t >= 15)} |",
        f"| preview >= 50x faster | {1000 * prev_t:.0f} ms: {ref_t / prev_t:.1f}x (medians "
        f"{med[ref_key] / med['ours, preview (preview=True)']:.1f}x) | {verdict(ref_t / prev_t >= 50)} |",
        f"| peak memory < 1 GB per frame | peak RSS {mem_full[1]:.0f} MB full, {mem_prev[1]:.0f} MB preview "
        f"({mem_full[1] - mem_full[0]:.0f} / {mem_prev[1] - mem_prev[0]:.0f} MB added by the upscale) | "
        f"{verdict(max(mem_full[1], mem_prev[1]) < 1024)} |",
        "",
        "## Speed (1920x1080 RGB + 160x90 ToF, in memory)",
        "",
    ] + speed_table(times, ref_key, args.repeat) + [""]
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "superpixel_upscale_speed.md")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(md) + "\n")
    log(f"wrote {path}")
    print("\n".join(md))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", default=str(REPO.parent / "shared" / "data"))
    p.add_argument("--samples", default=str(REPO / "samples"))
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results"))
    p.add_argument("--repeat", type=int, default=9)
    p.add_argument("--seeds", type=int, nargs="*", default=[])
    p.add_argument("--check-seeds", type=int, nargs="*", default=[],
                   help=f"captures with seeds no setting was chosen on (the record run: {' '.join(map(str, CHECK_SEEDS))})")
    p.add_argument("--quick", action="store_true", help="one Middlebury scene, no comparison methods but bicubic/gf2/fbs")
    p.add_argument("--speed-only", action="store_true",
                   help="only the speed and memory part; writes superpixel_upscale_speed.md to --out")
    args = p.parse_args(argv)
    t_start = time.time()
    if args.speed_only:
        return speed_only(args, t_start)

    # speed first: the timing then follows the moment the run was started at (on a shared
    # machine, one chosen when it is quiet), not the minutes of quality scenes
    log("speed")
    from depthkey.bench import load_sample

    sample = load_sample(str(REPO / "samples" / "studio.1001.exr"))
    times = speed(sample.rgb, sample.grid, sample.confidence, args.repeat)
    ref_key = "reference (skimage SLIC + numpy mode)"
    log("memory")
    mem_full = memory(sample.rgb, sample.grid, sample.confidence, {})
    mem_prev = memory(sample.rgb, sample.grid, sample.confidence, {"preview": True})

    scenes = bench.load_scenes(data_dir=args.data, samples_dir=args.samples, quick=args.quick)
    primary = [s for s in scenes if "-noisy-" not in s.name]
    noisy = [s for s in scenes if "-noisy-" in s.name]
    comparisons = [m for m in UPSCALE_METHODS if m != "superpixel"]
    if args.quick:
        comparisons = ["bicubic", "gf2", "fbs"]
    log("quality: primary scenes")
    rows = evaluate(primary, comparisons, VARIANTS)
    names = [s.name for s in primary]
    fl = floors(primary, {n: rows["default"][n][2] for n in names})
    rows_noisy = evaluate(noisy, comparisons, {"paper": VARIANTS["paper"], "default": {}}) if noisy else {}
    cap_cmp = [m for m in CAPTURE_METHODS if m in comparisons]
    rows_seeds, seed_names = {}, []
    if args.seeds:
        rows_seeds, seed_names = recaptured(primary, args.seeds, cap_cmp, {k: VARIANTS[k] for k in SEED_VARIANTS},
                                            "re-simulated")
    rows_check, check_names = {}, []
    if args.check_seeds:
        rows_check, check_names = recaptured(primary, args.check_seeds, cap_cmp,
                                             {k: VARIANTS[k] for k in CHECK_VARIANTS}, "check captures")

    # ---- bars
    bic = mean_of(rows, "bicubic", names, 0)
    ours = mean_of(rows, "default", names, 0)
    prev = mean_of(rows, "preview", names, 0)
    best_cmp = min(comparisons, key=lambda m: mean_of(rows, m, names, 0))
    best_cmp_nadec = mean_of(rows, best_cmp, names, 0)
    best_sm = min(comparisons, key=lambda m: mean_of(rows, m, names, 2))
    ref_t = min(times[ref_key])
    full_t = min(times["ours, full (default)"])
    prev_t = min(times["ours, preview (preview=True)"])
    med = {k: float(np.median(v)) for k, v in times.items()}
    gt_nadec = float(np.mean([fl[n][0] for n in names]))
    oracle_nadec = float(np.mean([fl[n][4] for n in names]))
    fly_floor = float(np.mean([fl[n][2] for n in names]))
    fly_gt = float(np.mean([fl[n][1] for n in names]))
    orphan_floor = float(np.mean([fl[n][3] for n in names]))
    orphan = mean_of(rows, "default", names, 5)

    md = [
        "# Superpixel ML upscaler (issue 5): quality and speed",
        "",
        f"Run {time.strftime('%Y-%m-%d %H:%M')} on {platform.machine()}, {os.cpu_count()} cores (shared), "
        f"{time.time() - t_start:.0f} s in all, by `benchmarks/bench_superpixel_upscale.py`"
        + (f" (--seeds {' '.join(map(str, args.seeds))})" if args.seeds else "")
        + (f" (--check-seeds {' '.join(map(str, args.check_seeds))})" if args.check_seeds else "") + ".",
        "",
        "## The bars",
        "",
        "| bar | measured | |",
        "|---|---|---|",
        f"| NADEC >= 60 % below bicubic (mean, primary scenes) | {100 * ours:.3f} % vs bicubic {100 * bic:.3f} %: "
        f"{100 * (1 - ours / bic):.0f} % below | {verdict(ours <= 0.4 * bic)} |",
        f"| NADEC below every comparison method | best comparison `{best_cmp}` {100 * best_cmp_nadec:.3f} % | {verdict(ours < best_cmp_nadec)} |",
        f"| RMSE smooth <= best comparison | {100 * mean_of(rows, 'default', names, 2):.2f} cm vs `{best_sm}` "
        f"{100 * mean_of(rows, best_sm, names, 2):.2f} cm | {verdict(mean_of(rows, 'default', names, 2) <= mean_of(rows, best_sm, names, 2))} |",
        f"| no flying pixels beyond the noise (orphan rule: between the surfaces and on none) | {100 * orphan:.2f} % "
        f"vs GT + noise {100 * orphan_floor:.2f} % (bicubic {100 * mean_of(rows, 'bicubic', names, 5):.2f} %) | "
        f"{verdict(orphan <= max(1.2 * orphan_floor, 0.001))} |",
        f"| (the same, 'between' rule of Table 1) | {100 * mean_of(rows, 'default', names, 3):.1f} % vs GT + noise "
        f"{100 * fly_floor:.1f} % (GT itself {100 * fly_gt:.1f} %) | {verdict(mean_of(rows, 'default', names, 3) <= 1.2 * fly_floor)} |",
        f"| full upscale >= 15x faster than the reference | {1000 * full_t:.0f} ms vs {1000 * ref_t:.0f} ms: "
        f"{ref_t / full_t:.1f}x (medians {med[ref_key] / med['ours, full (default)']:.1f}x) | {verdict(ref_t / full_t >= 15)} |",
        f"| preview >= 50x faster | {1000 * prev_t:.0f} ms: {ref_t / prev_t:.1f}x (medians "
        f"{med[ref_key] / med['ours, preview (preview=True)']:.1f}x) | {verdict(ref_t / prev_t >= 50)} |",
        f"| preview NADEC within 20 % of full | {100 * prev:.3f} % vs {100 * ours:.3f} % ({100 * (prev / ours - 1):+.0f} %) | {verdict(prev <= 1.2 * ours)} |",
        f"| peak memory < 1 GB per frame | peak RSS {mem_full[1]:.0f} MB full, {mem_prev[1]:.0f} MB preview, "
        f"of which {mem_full[0]:.0f} / {mem_prev[0]:.0f} MB before the upscale (interpreter, numba, "
        f"libraries, the frame): the upscale adds {mem_full[1] - mem_full[0]:.0f} / "
        f"{mem_prev[1] - mem_prev[0]:.0f} MB | {verdict(max(mem_full[1], mem_prev[1]) < 1024)} |",
        "",
        f"The ground truth itself scores NADEC {100 * gt_nadec:.3f} % on these scenes: the metric's 3-sigma intervals "
        "come from the bicubic base, so on Middlebury (object = a GT depth segment, patches holding slanted "
        "surfaces and other objects) a correct depth is penalised and smoothing is rewarded. The 60 % bar asks for "
        f"{100 * 0.4 * bic:.3f} %. The *superpixel oracle* (every superpixel of the default segmentation given the "
        f"median of the ground truth under it: a perfect constant per superpixel) scores {100 * oracle_nadec:.3f} %: "
        "what it gets wrong is where the superpixels cross the depth edges"
        + (", so no estimate that gives each superpixel of this segmentation one depth reaches the NADEC bars. "
           if oracle_nadec > 0.4 * bic and oracle_nadec >= best_cmp_nadec else ". ")
        + "Per scene:",
        "",
        "| scene | " + " | ".join(names) + " |",
        "|" + "---|" * (len(names) + 1),
        "| GT NADEC % | " + " | ".join(f"{100 * fl[n][0]:.2f}" for n in names) + " |",
        "| GT flying % | " + " | ".join(f"{100 * fl[n][1]:.1f}" for n in names) + " |",
        "| GT + noise (default's smooth RMSE) flying % | " + " | ".join(f"{100 * fl[n][2]:.1f}" for n in names) + " |",
        "| GT + noise orphan % | " + " | ".join(f"{100 * fl[n][3]:.2f}" for n in names) + " |",
        "| superpixel oracle NADEC % | " + " | ".join(f"{100 * fl[n][4]:.2f}" for n in names) + " |",
        "| default NADEC % | " + " | ".join(f"{100 * rows['default'][n][0]:.2f}" for n in names) + " |",
        "| default: its NADEC failures in the first pixel outside the object, % of them | "
        + " | ".join(f"{100 * fl[n][5][1]:.0f}" for n in names) + " |",
        "| ... of those, with the object's colour, % | " + " | ".join(f"{100 * fl[n][5][2]:.0f}" for n in names) + " |",
        "| default: its NADEC failures more than 3 px from the boundary, % of them | "
        + " | ".join(f"{100 * fl[n][5][3]:.0f}" for n in names) + " |",
        "| default orphan % | " + " | ".join(f"{100 * rows['default'][n][5]:.2f}" for n in names) + " |",
        "",
        sites_text(fl, rows, names),
        "",
        "## Quality: every method, and each extension alone on top of the paper",
        "",
        "NADEC in % per scene (best in bold), then means over the primary scenes; flying % = pixels within one ToF "
        "pixel of a GT depth edge whose depth lies between the two surfaces by more than 5 cm (`depthkey bench`'s "
        "measure); orphan % = those of them that no ground-truth depth within one ToF pixel matches (within 5 cm: "
        "depths that belong to nothing; the ground truth scores 0). `paper` = `**PAPER` (every switch off); `+x` = "
        "the paper with one switch on; `default` = every extension on (`surface=\"graph\"` with its colour term, "
        "native votes, flying-sample rejection, neighbour support, superpixels without votes grown from their "
        "neighbours, the pixel-level edge refinement (`refine_edges=2`), the surfaces behind thin structures de-biased (`thin=True`), "
        "in-between superpixels snapped to the side their colour matches (`snap=True`), the pixels of mixed "
        "footprints moved to the side the flying sample's reading asks for (`coverage=True`), the gaps under a ToF "
        "pixel opened where the sample reads farther than painted and the colour says which pixels (`gaps=True`), "
        "the near side's edge pixels of mostly the far side's colour given back to the far surface (`edge_alpha=0.5`); "
        f"`ambiguous=\"auto\"` splits bimodal superpixels only when they cover {SPLIT_FOOTPRINTS:g} ToF pixels or "
        "more, so not at this count), `default+split` adds the split, `default-thin` leaves out the thin-structure "
        "correction, `default-snap` the snap, `default-coverage` the coverage check, `default-gaps` the gaps, `default-colour` the "
        "colour term of the graph's smoothing and `default-alpha` the edge alpha; `preview+coverage` is the preview with "
        "the coverage check, which it leaves out. "
        "Every superpixel row but "
        "`paper` gets the "
        "ToF's confidence (the sample plate's channel, the simulator's for Middlebury), as `depthkey process` gives it "
        "a plate's: samples below 0.5 between two surfaces are flying. key err % = pixels of the sample plate whose "
        f"hard key `key_depth(depth, near={KEY_RANGE['near']}, far={KEY_RANGE['far']})` (the demo's range) differs "
        "from the ground truth's.",
        "",
        quality_table(rows, names, comparisons, VARIANTS),
        "",
    ]
    if rows_noisy:
        nn = [s.name for s in noisy]
        md += ["Provided noisy low-res inputs (the ground truth averaged over each block in disparity, plus noise: "
               "mixed at the edges too, linearly in disparity rather than as phasors):", "",
               quality_table(rows_noisy, nn, comparisons, {"paper": 0, "default": 0}), ""]
    if rows_seeds:
        md += [f"Re-simulated ToF captures (noise seeds {', '.join(map(str, args.seeds))}): the same scenes with new "
               "noise. The graph surface's settings (`graph_iterations=2`, `graph_tolerance=2`) were chosen on the primary "
               "scenes above, so these rows are the check on independent noise for them; the graph's colour term "
               "(`colour_sigma=8`) and the 4 SLIC iterations were chosen looking at these rows too (a setting had to "
               "help or be neutral on all three sets), so for those two they are a second set, not an unseen one:", "",
               quality_table(rows_seeds, seed_names, cap_cmp, SEED_VARIANTS), ""]
    if rows_check:
        cours, cbic, cbest, cbest_nadec = nadec_bars(rows_check, check_names, cap_cmp)
        at = next(i for i, line in enumerate(md) if line.startswith("| NADEC below every comparison")) + 1
        md.insert(at, f"| (both NADEC bars on the check captures, below) | {100 * cours:.3f} % vs bicubic {100 * cbic:.3f} % "
                      f"({100 * (1 - cours / cbic):.0f} % below); best comparison `{cbest}` {100 * cbest_nadec:.3f} % | "
                      f"{verdict(cours <= 0.4 * cbic and cours < cbest_nadec)} |")
        md += [check_section(rows_check, check_names, cap_cmp, args.check_seeds), ""]
    md += [
        "## Speed (1920x1080 RGB + 160x90 ToF, in memory)",
        "",
    ]
    md += speed_table(times, ref_key, args.repeat)
    md += [
        "",
        "The reference is a plain implementation of the paper: `skimage.segmentation.slic(rgb, n_segments=14400, "
        "start_label=0)` (default 10 iterations, its own L*a*b* conversion), the bicubic base and the histogram mode "
        "per superpixel with `np.bincount`. The per-stage rows are parts of the full case (timed separately).",
        "",
        "![quality and speed](superpixel_upscale.png)",
        "",
    ]
    os.makedirs(args.out, exist_ok=True)
    plot(os.path.join(args.out, "superpixel_upscale.png"), rows, names, comparisons, VARIANTS, times, ref_key)
    with open(os.path.join(args.out, "superpixel_upscale.md"), "w", encoding="utf-8") as fh:
        fh.write("\n".join(md) + "\n")
    log(f"wrote {os.path.join(args.out, 'superpixel_upscale.md')}")
    print("\n".join(md[:20]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
