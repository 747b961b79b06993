"""Edgel extraction for one channel: the enhanced Canny detector of thesis 5.1.

Per channel the image is blurred with a Gaussian of width sigma, differentiated,
thinned by non-maximum suppression along the gradient, and thresholded with
hysteresis between a low and a high gradient magnitude.  Every surviving pixel
is an *edgel* that keeps what the matcher needs: a sub-pixel position, its x and
y gradient, and the chain (8-connected contour) it belongs to.  Filtering and
chains are OpenCV's; thinning and hysteresis are OpenCV's Canny reproduced
exactly in a compiled pass (``stereo._kernels.edges_of``) that also lists the
edges, and what is gathered per edgel is one more (``stereo._kernels.edgel_points``).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from stereo.errors import StereoInputError


@dataclass(frozen=True)
class Edgels:
    """The edgels of one image in one channel, as parallel arrays (one entry per edgel).

    Attributes
    ----------
    x : ndarray of float32, shape (n,)
        Sub-pixel column (pixels) where the contour crosses the edgel's row: the
        peak of the gradient magnitude along the row.  This is the coordinate a
        disparity is measured in.
    y : ndarray of int32, shape (n,)
        Row (pixels).
    col : ndarray of int32, shape (n,)
        Integer column of the edgel's pixel.
    y_sub : ndarray of float32, shape (n,)
        Sub-pixel row: the magnitude peak along the column (pixels).
    gx, gy : ndarray of float32, shape (n,)
        Gradient of the blurred image (intensity/pixel).
    magnitude : ndarray of float32, shape (n,)
        Gradient magnitude (intensity/pixel).
    orientation : ndarray of float32, shape (n,)
        Gradient direction in degrees, in (-180, 180]; 0 points along +x,
        90 along +y (down).  Opposite contrast gives opposite directions.
    chain : ndarray of int32, shape (n,)
        Id of the connected contour (8-connectivity) the edgel belongs to.
    side_left, side_right : ndarray of float32, shape (n,)
        Blurred intensity (0-255) ``ceil(sigma) + 1`` pixels left and right of
        the edgel along its row: what the edge separates.
    shape : tuple of int
        (rows, columns) of the image the edgels come from.
    sides : ndarray of complex64, shape (n,), or None
        ``side_left + 1j * side_right``, the two sides in one array (the
        matcher compares both with one gather); None if not given.
    """

    x: np.ndarray
    y: np.ndarray
    col: np.ndarray
    y_sub: np.ndarray
    gx: np.ndarray
    gy: np.ndarray
    magnitude: np.ndarray
    orientation: np.ndarray
    chain: np.ndarray
    side_left: np.ndarray
    side_right: np.ndarray
    shape: tuple[int, int]
    sides: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.x.shape[0])


def as_gray(image: np.ndarray) -> np.ndarray:
    """A float32 single-channel copy of ``image`` (RGB is converted by luminance)."""
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] in (3, 4):
        arr = cv2.cvtColor(np.ascontiguousarray(arr[..., :3]), cv2.COLOR_RGB2GRAY)
    if arr.ndim != 2:
        raise StereoInputError(
            f"image of shape {arr.shape} is neither gray (H, W) nor colour (H, W, 3)"
        )
    return np.ascontiguousarray(arr, dtype=np.float32)


# Gradients are thinned as int16 in units of 1/16 intensity/pixel.
_FIXED = 16.0


def _canny_thresholds(low: float, high: float) -> tuple[int, int]:
    """OpenCV's Canny thresholds on dx² + dy² (L2 gradient) for ours in intensity/pixel.

    As ``cv2.Canny(dx, dy, max(low, 1e-3) * 16, high * 16, L2gradient=True)``
    makes them: swapped if out of order, clipped to 32767, squared if positive,
    floored.
    """
    t = sorted((max(low, 1e-3) * _FIXED, high * _FIXED))
    out = []
    for v in t:
        v = min(32767.0, v)
        if v > 0:
            v *= v
        out.append(math.floor(v))
    return out[0], out[1]


def gradients(image: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blur ``image`` with a Gaussian of width ``sigma`` (pixels) and differentiate it.

    Returns the blurred image and int16 gx, gy in 1/16 intensity/pixel (the
    3x3 Sobel kernel has a gain of 8, so a ramp of slope s reads 16 s).
    """
    gray = as_gray(image)
    blurred = np.empty_like(gray)
    gx = np.empty(gray.shape, np.int16)
    gy = np.empty(gray.shape, np.int16)
    _filter_into(gray, sigma, blurred, gx, gy)
    return blurred, gx, gy


def _filter_into(
    gray: np.ndarray, sigma: float, blurred: np.ndarray, gx: np.ndarray, gy: np.ndarray
) -> None:
    """:func:`gradients` written into given arrays (views of a canvas are fine)."""
    cv2.GaussianBlur(gray, (0, 0), sigmaX=float(sigma), dst=blurred,
                     borderType=cv2.BORDER_REPLICATE)
    scale = _FIXED / 8.0
    cv2.Sobel(blurred, cv2.CV_16S, 1, 0, dst=gx, ksize=3, scale=scale,
              borderType=cv2.BORDER_REPLICATE)
    cv2.Sobel(blurred, cv2.CV_16S, 0, 1, dst=gy, ksize=3, scale=scale,
              borderType=cv2.BORDER_REPLICATE)


def _check_channel(sigma: float, low: float, high: float) -> None:
    if not sigma > 0:
        raise StereoInputError(f"sigma = {sigma} px: the blur width must be positive")
    if low > high:
        raise StereoInputError(f"low threshold {low} is above high threshold {high}")


def detect_edgels(
    image: np.ndarray, *, sigma: float, low: float, high: float,
    roi: tuple[int, int, int, int] | None = None,
) -> Edgels:
    """Find the edgels of ``image`` for one channel.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        Gray (or RGB) image, intensities 0-255.
    sigma : float
        Width of the Gaussian blurring kernel (pixels), table 5.1: 0.1-5.0.
    low : float
        Low hysteresis threshold on gradient magnitude (intensity/pixel), 0-255:
        a thinned pixel at least this strong is an edgel if its contour holds a
        pixel at least ``high`` strong.
    high : float
        High hysteresis threshold (intensity/pixel), 1-255, ``high >= low``.
    roi : (x0, y0, x1, y1), optional
        Box (pixels) whose edgels are returned; default the whole image.  Columns
        more than ``3 sigma + 3`` pixels left of it are dropped before filtering,
        as context the blur hardly reaches; contours are followed (hysteresis,
        chains) over everything that is filtered.

    Returns
    -------
    Edgels
        Sorted by row, then column; in the coordinates of ``image``.

    Notes
    -----
    Non-maximum suppression and hysteresis are OpenCV's Canny (L2 magnitude,
    reproduced exactly by a compiled kernel) on our own blurred gradients; the
    sub-pixel position is the peak of a
    parabola through the magnitudes along the gradient, moved along the
    contour back to the edgel's row.
    """
    _check_channel(sigma, low, high)
    return _detect([(as_gray(image), float(sigma), float(low), float(high), roi, True)])[0]


def detect_channels(
    left: np.ndarray, right: np.ndarray, channels: Sequence[Sequence[float]], *,
    roi: tuple[int, int, int, int] | None = None, right_chains: bool = False,
) -> list[tuple[Edgels, Edgels]]:
    """The edgels of both views in every channel: :func:`detect_edgels` in one pass.

    Parameters
    ----------
    left, right : ndarray, shape (H, W) or (H, W, 3)
        The two views, intensities 0-255.
    channels : sequence of (sigma, low, high)
        As the keywords of :func:`detect_edgels` (pixels, intensity/pixel).
    roi : (x0, y0, x1, y1), optional
        Box of the *left* view whose edgels are returned (``detect_edgels``'s
        ``roi``); the right view's are all returned.
    right_chains : bool
        Label the right view's contours too; by default its ``chain`` is -1
        (the matcher follows chains in the left view only).

    Returns
    -------
    list of (Edgels, Edgels)
        (left, right) per channel, in the order given; each exactly what
        :func:`detect_edgels` returns for that view and channel (chain ids
        are numbered per view and channel, as there).
    """
    lg, rg = as_gray(left), as_gray(right)
    jobs = []
    for channel in channels:
        sigma, low, high = (float(v) for v in channel)
        _check_channel(sigma, low, high)
        jobs += [(lg, sigma, low, high, roi, True), (rg, sigma, low, high, None, right_chains)]
    found = _detect(jobs)
    return [(found[i], found[i + 1]) for i in range(0, len(found), 2)]


def kernels():
    """The compiled kernels (``stereo._kernels``), imported on first use.

    Importing them starts numba and loads (on a fresh checkout: compiles, some
    seconds, cached beside the module) every kernel; a process that never matches
    does not pay that.  :func:`stereo.prepare` does it ahead of a timed match.
    """
    import stereo._kernels as compiled

    return compiled


_Job = tuple[np.ndarray, float, float, float, "tuple[int, int, int, int] | None", bool]
_CANVAS = threading.local()


def _canvas(shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """blurred, dx, dy, edges, labels, mask, marks, found, stack arrays of ``shape``,
    kept per thread and reused.

    Fresh arrays of a tile canvas's size come from the kernel page by page; a
    match spent about a tenth of its time in those page faults.  dx and dy are
    zeroed (separator rows and cropped columns must read as zero gradient);
    the others are overwritten where they are read (marks, found and stack are
    the edge kernel's work arrays: a map with a one-pixel border, and two
    lists of pixels).
    """
    got = getattr(_CANVAS, "arrays", None)
    if got is None or got[0].shape != shape:
        h, w = shape
        got = (np.empty(shape, np.float32), np.empty(shape, np.int16),
               np.empty(shape, np.int16), np.empty(shape, np.uint8), np.empty(shape, np.int32),
               np.empty(shape, bool), np.empty((h + 2) * (w + 2), np.uint8),
               np.empty(h * w, np.int32), np.empty(h * w, np.int32))
        _CANVAS.arrays = got
    return got


def _detect(jobs: Sequence[_Job]) -> list[Edgels]:
    """The edgels of every (gray image, sigma, low, high, roi, chains) job.

    The per-call costs of OpenCV and numpy outweigh the per-pixel work on tile-sized
    images, so every job's gradients become one band of a single canvas, one zero
    row apart.  Canny reads outside its input as zero gradient and a zero-gradient
    pixel is never an edgel, so each band is thinned, thresholded and labelled
    exactly as it would be alone (with its own thresholds: they are per row);
    columns keep their image coordinates (a job's cropped-off left part stays
    zero).  Contours are labelled per band, and only
    for jobs that ask for chains (others get chain -1).
    """
    if not jobs:
        return []
    bands = []  # (gray, sigma, low, high, roi, first row, first column)
    row = 0
    for gray, sigma, low, high, roi, chains in jobs:
        cx0 = 0 if roi is None else max(0, int(roi[0]) - int(3 * sigma) - 3)
        bands.append((gray, sigma, low, high, roi, row, cx0, chains))
        row += gray.shape[0] + 1
    width = max(b[0].shape[1] for b in bands)
    shape = (row - 1, width)
    blurred, dx, dy, edges, labels, _, marks, found, stack = _canvas(shape)
    lows = np.full(shape[0], np.iinfo(np.int32).max, np.int32)
    highs = lows.copy()
    inner = np.zeros(shape[0], np.uint8)
    firsts = np.full(shape[0], -1, np.int32)
    lasts = firsts.copy()
    for gray, sigma, low, high, _, r0, c0, _ in bands:
        h, w = gray.shape
        box = (slice(r0, r0 + h), slice(c0, w))
        _filter_into(gray[:, c0:] if c0 else gray, sigma, blurred[box], dx[box], dy[box])
        # Zero gradient where nothing is filtered: the cropped-off columns, the
        # columns right of a narrower image, the separator row below.
        for g in (dx, dy):
            g[r0:r0 + h, :c0] = 0
            g[r0:r0 + h, w:] = 0
            g[r0 + h:r0 + h + 1] = 0
        lows[r0:r0 + h], highs[r0:r0 + h] = _canny_thresholds(low, high)
        # A band's outer rows and columns hold no edges (after hysteresis).
        inner[r0 + 1:r0 + h - 1] = 1
        firsts[r0:r0 + h] = c0
        lasts[r0:r0 + h] = w - 1
    n = kernels().edges_of(dx, dy, lows, highs, inner, firsts, lasts, marks, found, stack, edges)
    for gray, _, _, _, _, r0, c0, chains in bands:
        h, w = gray.shape
        if chains:
            # Columns left of c0 hold no edges: label only the filtered part.
            cv2.connectedComponents(edges[r0:r0 + h, c0:w], labels=labels[r0:r0 + h, c0:w],
                                    connectivity=8, ltype=cv2.CV_32S)
    # Everything per edgel in one compiled pass over the edges, in raster order:
    # position, sub-pixel fit, gradient, chain and sides (stereo._kernels).  Only
    # the box's edgels are kept (chains were labelled over the whole context).
    params = []
    for gray, sigma, _, _, roi, r0, c0, chains in bands:
        h, w = gray.shape
        x0, y0, x1, y1 = (0, 0, w, h) if roi is None else (int(v) for v in roi)
        params.append((r0, w, c0, chains, int(np.ceil(sigma)) + 1, max(y0, 1), min(y1, h - 1),
                       max(x0, c0 + 1), min(x1, w - 1)))
    params = np.array(params, np.int64).T.copy()
    x, y, xs, y_sub, gx, gy, mag, orientation, chain, sides, bounds = kernels().edgel_points(
        found, n, dx, dy, blurred, labels, *params)
    # Both sides as (left, right) pairs: complex64 for the matcher.
    side_left, side_right = sides[:, 0], sides[:, 1]
    sides = sides.view(np.complex64).reshape(-1)
    out = []
    for k, band in enumerate(bands):
        a, b = bounds[k], bounds[k + 1]
        out.append(Edgels(
            x=x[a:b], y=y[a:b], col=xs[a:b], y_sub=y_sub[a:b], gx=gx[a:b], gy=gy[a:b],
            magnitude=mag[a:b], orientation=orientation[a:b], chain=chain[a:b],
            side_left=side_left[a:b], side_right=side_right[a:b], shape=band[0].shape,
            sides=sides[a:b],
        ))
    return out

