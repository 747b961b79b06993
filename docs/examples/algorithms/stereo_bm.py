"""Your own algorithm, tuned by TEACHER: OpenCV's block matcher (StereoBM).

Run it from the repository's folder:

    .venv/bin/teacher tune --evaluator docs/examples/algorithms/stereo_bm.py --budget 120

The module is the whole contract (docs/rules.md, "Tune your own algorithm"): a
``name``, the ``parameters`` with their ranges, the test ``images`` (here the
tiles of the built-in motorcycle pair) and ``evaluate(params, image)``, which
returns a quality >= 0 and optionally its parts.  The quality here is the share
of the tile's pixels with ground truth that StereoBM matches within 2 px: its
density times its accuracy, the same shape as TEACHER's own objective.
"""

from __future__ import annotations

import cv2
import numpy as np

from stereo import Database

name = "stereo-bm"
parameters = [
    {"name": "block", "low": 5, "high": 31, "integer": True, "unit": "px", "default": 15},
    {"name": "uniqueness", "low": 0, "high": 40, "integer": True, "unit": "%", "default": 10},
    {"name": "texture", "low": 0, "high": 60, "integer": True, "default": 10},
    {"name": "prefilter_cap", "low": 1, "high": 63, "integer": True, "default": 31},
]
seeds = {"opencv": {"block": 15, "uniqueness": 10, "texture": 10, "prefilter_cap": 31}}

_DATABASE = Database.open()  # the built-in motorcycle pair, cut into 128-px tiles
images = _DATABASE.ids()


def evaluate(params, image):
    views = _DATABASE.views(image)
    block = params["block"] | 1  # StereoBM wants an odd block size
    search = max(16, -(-views.search // 16) * 16)  # a multiple of 16, as StereoBM wants
    bm = cv2.StereoBM_create(numDisparities=search, blockSize=block)
    bm.setUniquenessRatio(params["uniqueness"])
    bm.setTextureThreshold(params["texture"])
    bm.setPreFilterCap(params["prefilter_cap"])
    disparity = bm.compute(_gray8(views.left), _gray8(views.right)).astype(np.float32) / 16
    x0, y0, x1, y1 = views.tile.roi
    d = disparity[y0:y1, x0:x1]
    gt = views.gt_tile
    known = np.isfinite(gt) & (gt > 0)
    matched = known & (d > 0)
    good = matched & (np.abs(d - gt) <= 2.0)
    density = matched.sum() / max(known.sum(), 1)
    accuracy = good.sum() / max(matched.sum(), 1)
    return float(density * accuracy), {"density": float(density), "accuracy": float(accuracy)}


def _gray8(view: np.ndarray) -> np.ndarray:
    return np.clip(view, 0, 255).astype(np.uint8)
