"""Synthetic stereo scenes with exact ground truth, for tests.

Both views are rendered from one continuous texture (a coarse random pattern
interpolated bicubically), so a sub-pixel disparity is exact, not an
interpolation artefact of one view.
"""

from __future__ import annotations

import cv2
import numpy as np

from stereo.database import Scene, make_scene


def texture(height: int, width: int, *, seed: int = 0, grain: float = 6.0,
            contrast: float = 160.0) -> tuple[np.ndarray, float]:
    """A random texture as a coarse grid of values and the grain (pixels per cell)."""
    rng = np.random.default_rng(seed)
    rows = int(np.ceil(height / grain)) + 4
    cols = int(np.ceil(width / grain)) + 4
    grid = (128.0 + contrast * (rng.random((rows, cols)) - 0.5)).astype(np.float32)
    return grid, grain


def sample(grid: np.ndarray, grain: float, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The texture at real-valued pixel coordinates (bicubic between grid cells)."""
    mx = (xs / grain + 2.0).astype(np.float32)
    my = (ys / grain + 2.0).astype(np.float32)
    return cv2.remap(grid, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def _render(grid: np.ndarray, grain: float, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    # Supersample 4x4 per pixel: a camera integrates over the pixel, and the
    # averaging keeps the bicubic texture from aliasing.
    acc = np.zeros(xs.shape, dtype=np.float32)
    offs = (np.arange(4) + 0.5) / 4 - 0.5
    for oy in offs:
        for ox in offs:
            acc += sample(grid, grain, xs + ox, ys + oy)
    return np.clip(acc / 16.0, 0, 255)


def textured_plane(disparity: float = 7.25, *, size: tuple[int, int] = (128, 224),
                   seed: int = 1) -> Scene:
    """A fronto-parallel textured plane at ``disparity`` pixels (height, width = size)."""
    return slanted_plane(disparity, 0.0, size=size, seed=seed, name="plane")


def slanted_plane(disparity: float = 6.0, slope: float = 0.04, *,
                  size: tuple[int, int] = (128, 224), seed: int = 2,
                  name: str = "slanted") -> Scene:
    """A plane slanted about the vertical axis: d(x) = disparity + slope * x (pixels)."""
    h, w = size
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    grid, grain = texture(h, w + int(disparity + abs(slope) * w) + 8, seed=seed)
    left = _render(grid, grain, xs, ys)
    # Right pixel xr sees the left point x with x - d(x) = xr.
    right = _render(grid, grain, (xs + disparity) / (1.0 - slope), ys)
    gt = (disparity + slope * xs).astype(np.float32)
    return make_scene(name, left, right, gt, source=f"synthetic:{name}")


def layered(background: float = 4.0, foreground: float = 12.0, *,
            size: tuple[int, int] = (128, 224), box: tuple[int, int, int, int] | None = None,
            seed: int = 3) -> Scene:
    """A textured rectangle at ``foreground`` px in front of a plane at ``background`` px.

    ``box`` is the rectangle in the left view, (x0, y0, x1, y1); the background
    it hides in the right view is occluded, its ground truth still the plane's.
    """
    h, w = size
    x0, y0, x1, y1 = box if box is not None else (w // 2 - 30, h // 4, w // 2 + 40, 3 * h // 4)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    bg, grain = texture(h, w + 32, seed=seed)
    fg, _ = texture(h, w + 32, seed=seed + 100)
    inside = (xs >= x0) & (xs < x1) & (ys >= y0) & (ys < y1)
    left = np.where(inside, _render(fg, grain, xs, ys), _render(bg, grain, xs, ys))
    rin = (xs >= x0 - foreground) & (xs < x1 - foreground) & (ys >= y0) & (ys < y1)
    right = np.where(rin, _render(fg, grain, xs + foreground, ys),
                     _render(bg, grain, xs + background, ys))
    gt = np.where(inside, foreground, background).astype(np.float32)
    return make_scene("layered", left, right, gt, source="synthetic:layered")
