"""Pictures of what the matcher saw on one tile (thesis 6.1), as PNG files.

For one or two candidates on one tile of a stereo database:

``<tile>_pair.png``
    The stereo pair with the right image shown on the left, as the thesis
    does, so a reader can merge them by crossing the eyes; and the ground truth.
``<tile>_edges.png``
    The left and right edge maps of every channel of every candidate, the
    candidates side by side.
``<tile>_matches.png``
    Per candidate: the matched edgels coloured by disparity (the thesis's
    "3-D edges"), the error of each matched edgel against ground truth, and
    the nearest-neighbour disparity map (an indication of depth only: it does
    not preserve object outlines).

For a dense matcher (an evaluator with ``disparity(params, tile)``, such as
OpenCV's SGBM) the edge and match pictures are replaced by
``<tile>_disparity.png``: per candidate its disparity map and its error
against ground truth.

Everything is drawn on the matcher's crop of the tile (the scored square plus
the left margin it needs), with the scored square outlined.  Uses
matplotlib's Agg backend: no display is needed.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from knowledge_base.space import Params
from stereo import detect_edgels, match_pair

PANEL_INCHES = 2.6
DPI = 100


def tile_slug(tile_id: str) -> str:
    """A file-name-safe form of a tile id (``motorcycle@128,0`` -> ``motorcycle_128_0``)."""
    return re.sub(r"[^A-Za-z0-9.-]+", "_", tile_id).strip("_")


def tile_pictures(evaluator, tile_id: str, candidates: Sequence[tuple[str, Params]],
                  out_dir: str | Path) -> list[Path]:
    """Write the section-6.1 pictures of ``candidates`` on ``tile_id`` into ``out_dir``.

    Parameters
    ----------
    evaluator : a stereo evaluator (engine/algorithms/)
        Gives the database (``.db``), e_max (``.objective``) and either the
        matcher's options (``.matcher``, and ``.options(params, tile)`` when
        candidates set them too) or a dense ``disparity(params, tile)``.
    tile_id : str
        A tile of the database, e.g. ``motorcycle@128,0``.
    candidates : sequence of (label, Params)
        One or two (label names the candidate in captions, e.g. ``seed5`` or
        ``C41 0.6-2.0-5.0``).
    out_dir : path
        Created if missing.

    Returns
    -------
    list of Path
        The files written: pair, edges, matches (pair, disparity for a dense matcher).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    views = evaluator.db.views(tile_id)
    slug = tile_slug(tile_id)
    e_max = float(getattr(evaluator.objective, "e_max", 5.0))
    if callable(getattr(evaluator, "disparity", None)):
        maps = [evaluator.disparity(p, tile_id) for _, p in candidates]
        return [_pair(views, tile_id, out / f"{slug}_pair.png"),
                _dense(views, tile_id, candidates, maps, e_max, out / f"{slug}_disparity.png")]
    results = []
    for _, p in candidates:
        own = getattr(evaluator, "options", None)  # the candidate's matcher options, if tuned
        options = {"search": views.search,
                   **(own(p, tile_id) if callable(own) else evaluator.matcher)}
        results.append(match_pair(views.left, views.right, channels=p.channels,
                                  roi=views.tile.roi, **options))
    return [
        _pair(views, tile_id, out / f"{slug}_pair.png"),
        _edges(views, tile_id, candidates, out / f"{slug}_edges.png"),
        _matches(views, tile_id, candidates, results, e_max, out / f"{slug}_matches.png"),
    ]


def _roi_box(ax, roi) -> None:
    x0, y0, x1, y1 = roi
    ax.add_patch(Rectangle((x0 - 0.5, y0 - 0.5), x1 - x0, y1 - y0, fill=False,
                           edgecolor="tab:orange", linewidth=0.8, linestyle="--"))


def _clean(ax) -> None:
    ax.set_xticks([])
    ax.set_yticks([])


def _disparity_limits(views) -> tuple[float, float]:
    known = views.gt[np.isfinite(views.gt)]
    if known.size == 0:
        return 0.0, float(views.search)
    return float(np.percentile(known, 1)), float(np.percentile(known, 99))


def _pair(views, tile_id: str, path: Path) -> Path:
    fig, axes = plt.subplots(1, 3, figsize=(3 * PANEL_INCHES, PANEL_INCHES + 0.5), dpi=DPI)
    lo, hi = _disparity_limits(views)
    for ax, img, title in ((axes[0], views.right, "right view"),
                           (axes[1], views.left, "left view")):
        ax.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
        ax.set_title(title, fontsize=9)
        _roi_box(ax, views.tile.roi)
        _clean(ax)
    im = axes[2].imshow(views.gt, cmap="viridis", vmin=lo, vmax=hi, interpolation="nearest")
    axes[2].set_title("ground truth disparity (px)", fontsize=9)
    _roi_box(axes[2], views.tile.roi)
    _clean(axes[2])
    fig.colorbar(im, ax=axes[2], fraction=0.046, pad=0.04)
    fig.suptitle(f"tile {tile_id}: stereo pair, right image on the left (cross your eyes)",
                 fontsize=10)
    return _save(fig, path)


def _edge_map(image: np.ndarray, channel) -> tuple[np.ndarray, int]:
    sigma, low, high = (float(v) for v in channel)
    e = detect_edgels(image, sigma=sigma, low=low, high=high)
    m = np.zeros(image.shape[:2], dtype=np.uint8)
    m[e.y, e.col] = 1
    return m, len(e)


def _edges(views, tile_id: str, candidates, path: Path) -> Path:
    rows = max(p.n_channels for _, p in candidates)
    cols = 2 * len(candidates)
    fig, axes = plt.subplots(rows, cols, squeeze=False, dpi=DPI,
                             figsize=(cols * PANEL_INCHES, rows * PANEL_INCHES + 0.6))
    for c, (label, params) in enumerate(candidates):
        for k in range(rows):
            for side, (img, name) in enumerate(((views.left, "left"), (views.right, "right"))):
                ax = axes[k][2 * c + side]
                _clean(ax)
                if k >= params.n_channels:
                    ax.axis("off")
                    continue
                ch = params.channels[k]
                m, n = _edge_map(img, ch)
                ax.imshow(m, cmap="gray_r", vmin=0, vmax=1, interpolation="nearest")
                if name == "left":
                    _roi_box(ax, views.tile.roi)
                ax.set_title(f"{label}\nchannel {k + 1} ({ch[0]:.1f}-{ch[1]:.1f}-{ch[2]:.1f}), "
                             f"{name}: {n} edgels", fontsize=7)
    fig.suptitle(f"tile {tile_id}: edge maps per channel, coarsest first", fontsize=10)
    return _save(fig, path)


def _matches(views, tile_id: str, candidates, results, e_max: float, path: Path) -> Path:
    rows = len(candidates)
    fig, axes = plt.subplots(rows, 3, squeeze=False, dpi=DPI,
                             figsize=(3 * PANEL_INCHES + 2.4, rows * PANEL_INCHES + 0.6))
    lo, hi = _disparity_limits(views)
    h, w = views.left.shape[:2]
    for r, ((label, _), res) in enumerate(zip(candidates, results)):
        m = res.matches
        ax = axes[r][0]
        ax.set_facecolor("black")
        sc = ax.scatter(m.x, m.y, c=m.disparity, s=1.5, cmap="viridis", vmin=lo, vmax=hi,
                        marker="s", linewidths=0)
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_aspect("equal")
        ax.set_title(f"{label}\n3-D edges: {len(m)} matched edgels", fontsize=7)
        _roi_box(ax, res.roi)
        _clean(ax)
        fig.colorbar(sc, ax=ax, fraction=0.046, pad=0.04, label="disparity (px)")

        ax = axes[r][1]
        gt = views.gt[m.y, m.col] if len(m) else np.zeros(0)
        err = np.abs(m.disparity - gt)
        known = np.isfinite(err)
        ax.set_facecolor("0.85")
        sc = ax.scatter(m.x[known], m.y[known], c=err[known], s=1.5, cmap="inferno_r",
                        vmin=0, vmax=e_max, marker="s", linewidths=0)
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_aspect("equal")
        mean_err = float(err[known].mean()) if known.any() else float("nan")
        ax.set_title(f"{label}\n|error| vs ground truth: mean {mean_err:.2f} px "
                     f"({int(known.sum())} scored)", fontsize=7)
        _roi_box(ax, res.roi)
        _clean(ax)
        fig.colorbar(sc, ax=ax, fraction=0.046, pad=0.04, label="px")

        ax = axes[r][2]
        dense = res.dense
        im = ax.imshow(dense, cmap="viridis", vmin=lo, vmax=hi, interpolation="nearest")
        ax.set_title(f"{label}\nnearest-neighbour disparity map, density {res.density:.3f}",
                     fontsize=7)
        _roi_box(ax, res.roi)
        _clean(ax)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="px")
    fig.suptitle(f"tile {tile_id}: matches, errors and disparity", fontsize=10)
    return _save(fig, path)


def _dense(views, tile_id: str, candidates, maps, e_max: float, path: Path) -> Path:
    rows = len(candidates)
    fig, axes = plt.subplots(rows, 2, squeeze=False, dpi=DPI,
                             figsize=(2 * PANEL_INCHES + 1.6, rows * PANEL_INCHES + 0.6))
    lo, hi = _disparity_limits(views)
    roi = views.tile.roi
    for r, ((label, _), disp) in enumerate(zip(candidates, maps)):
        valid = np.isfinite(disp)
        ax = axes[r][0]
        im = ax.imshow(disp, cmap="viridis", vmin=lo, vmax=hi, interpolation="nearest")
        ax.set_title(f"{label}\ndisparity: {int(valid.sum())} pixels", fontsize=7)
        _roi_box(ax, roi)
        _clean(ax)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="disparity (px)")
        ax = axes[r][1]
        err = np.abs(disp - views.gt)
        known = np.isfinite(err)
        im = ax.imshow(np.where(known, err, np.nan), cmap="inferno_r", vmin=0, vmax=e_max,
                       interpolation="nearest")
        mean_err = float(err[known].mean()) if known.any() else float("nan")
        ax.set_title(f"{label}\n|error| vs ground truth: mean {mean_err:.2f} px", fontsize=7)
        _roi_box(ax, roi)
        _clean(ax)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="px")
    fig.suptitle(f"tile {tile_id}: disparity and error", fontsize=10)
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
