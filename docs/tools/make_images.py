"""Regenerate the README's pictures from the bundled sample plate.

    .venv/bin/python docs/tools/make_images.py

Writes ``docs/images/demo_preview.png`` (what ``make demo`` previews: RGB | depth | key) and
``docs/images/key_edges.png`` (the key at three edges of the actor: bicubic upscaling, the plain
superpixel method of Hach et al. and depthkey's default, beside the ground-truth matte).
"""

from __future__ import annotations

import os
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, REPO)

import depthkey  # noqa: E402
from depthkey.viz import colorize_depth, display_rgb, side_by_side, write_png  # noqa: E402

NEAR, FAR = 1.2, 2.05
#: crop centres (row, column) on the actor's outline: the head, a hand with a thin prop, a shoulder
CROPS = ((150, 830), (330, 1560), (520, 730))
HALF = 60


def main() -> int:
    plate = depthkey.read_plate(os.path.join(REPO, "samples", "studio.1001.exr"))
    reg = depthkey.register_depth(plate.depth, plate.calib, plate.rgb_size)
    runs = {
        "bicubic": depthkey.upscale(plate.rgb, reg.grid, method="bicubic"),
        "superpixel, paper": depthkey.upscale(plate.rgb, reg.grid, method="superpixel", **depthkey.SUPERPIXEL_PAPER),
        "superpixel (default)": depthkey.upscale(plate.rgb, reg.grid, method="superpixel"),
    }
    keys = {k: depthkey.key_depth(d, near=NEAR, far=FAR) for k, d in runs.items()}
    default = runs["superpixel (default)"]
    write_png(os.path.join(REPO, "docs", "images", "demo_preview.png"),
              side_by_side(display_rgb(plate.rgb), colorize_depth(default),
                           (keys["superpixel (default)"] * 255 + 0.5).astype(np.uint8), width=1920))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gt = plate.ground_truth["Z"]
    truth = depthkey.key_depth(np.where(gt > 0, gt, np.nan).astype(np.float32), near=NEAR, far=FAR)
    cols = {"RGB": None, "ground truth": truth, **keys}
    fig, axes = plt.subplots(len(CROPS), len(cols), figsize=(2.6 * len(cols), 2.6 * len(CROPS)))
    for r, (cy, cx) in enumerate(CROPS):
        sl = (slice(cy - HALF, cy + HALF), slice(cx - HALF, cx + HALF))
        for c, (name, img) in enumerate(cols.items()):
            ax = axes[r, c]
            ax.axis("off")
            if img is None:
                ax.imshow(display_rgb(plate.rgb[sl]), interpolation="nearest")
            else:
                ax.imshow(img[sl], cmap="gray", vmin=0, vmax=1, interpolation="nearest")
            if r == 0:
                ax.set_title(name, fontsize=10)
    fig.suptitle(f"Depth key {NEAR}-{FAR} m at three edges of the actor (120x120 px crops of the 1080p sample)", fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(REPO, "docs", "images", "key_edges.png"), dpi=80)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
