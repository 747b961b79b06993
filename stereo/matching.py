"""Coarse-to-fine edgel matching along epipolar lines (thesis 5.1, figure 5.1, table 2.2).

The images are rectified: a left edgel at (x, y) corresponds to a right edgel
at (x - d, y) with disparity d >= 0, give or take a vertical tolerance.  Each
channel (sigma, low, high), coarsest first, extracts edgels in both views and
matches every left edgel of the region of interest against the right edgels
in its search window:

* similarity (table 2.2): gradient magnitudes within ``gradient`` of each other
  and gradient directions within ``orientation`` degrees (so contrast polarity
  must agree);
* uniqueness: a left edgel whose acceptable partners lie at different
  disparities is *ambiguous* and left unmatched; one with none is *dissimilar*;
  and a right edgel claimed by two left edgels of the same channel is given to
  neither (counted as ambiguous);
* figural continuity: an ambiguous edgel whose chain (connected contour) has
  unambiguous matches takes the partner that agrees with the chain's median
  disparity, if exactly one does;
* side similarity (not in the thesis): the blurred intensities just left and
  right of the two edgels must agree within ``intensity``;
* coarse to fine: the disparities found so far predict the disparity of the
  next channel's edgels (the median of the nearest earlier matches left and
  right on the edgel's row and the rows above and below), whose window
  shrinks to ``prediction +- refine``.  Edgels with no earlier match within
  ``reach`` keep the initial window.

The result keeps every channel's matches; the disparity map holds, per pixel,
the finest channel's value, without coarse matches the finest channel
contradicts next to them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from stereo.edgels import Edgels, as_gray, detect_channels, kernels
from stereo.errors import StereoInputError

# Work-count weights (see MatchResult.work): nominal seconds per elementary
# operation, fitted once to CPU time on the 2-vCPU development machine so that a
# work count reads like a CPU time but does not depend on the clock.
WORK_PER_PIXEL = 2.5e-8   # one channel's filtering + thinning, per pixel per view
WORK_PER_EDGEL = 3.0e-7   # per edgel found (both views): sub-pixel fit, prediction, grouping
WORK_PER_PAIR = 3.5e-8    # per candidate pair compared

# Two partners closer than this in disparity (pixels) are the same feature seen
# on adjacent rows, not an ambiguity.
SAME_FEATURE_PX = 1.0


@dataclass(frozen=True)
class ChannelDiagnostics:
    """What happened in one channel.

    edgels       left edgels offered for matching (inside the region of interest)
    right_edgels right edgels found
    matched      left edgels given a disparity
    ambiguous    left edgels with acceptable partners at different disparities
                 (or whose partner was claimed twice), left unmatched
    dissimilar   left edgels with no acceptable partner in their window
    resolved     ambiguous edgels rescued by figural continuity (included in matched)
    predicted    left edgels whose window a coarser channel narrowed
    pairs        candidate pairs compared
    seconds      wall time of the channel (seconds), with an equal share of the
                 detection all channels run together
    work         the channel's share of MatchResult.work (deterministic)
    """

    sigma: float
    low: float
    high: float
    edgels: int
    right_edgels: int
    matched: int
    ambiguous: int
    dissimilar: int
    resolved: int
    predicted: int
    pairs: int
    seconds: float
    work: float = 0.0


@dataclass(frozen=True)
class Matches:
    """Matched left edgels of all channels, as parallel arrays.

    x (sub-pixel column, px), y (row), col (pixel column), disparity (px,
    ``x_right = x - disparity``), channel (0 = coarsest).
    """

    x: np.ndarray
    y: np.ndarray
    col: np.ndarray
    disparity: np.ndarray
    channel: np.ndarray

    def __len__(self) -> int:
        return int(self.x.shape[0])


@dataclass(frozen=True)
class MatchResult:
    """The outcome of :func:`match_pair`.

    Attributes
    ----------
    matches : Matches
        Every matched left edgel of every channel.
    disparity : ndarray of float32, shape (H, W)
        Sparse disparity map (px) of the left view, NaN where nothing matched;
        where several channels matched a pixel, the finest one's value.
    channels : tuple of ChannelDiagnostics
        One per channel, coarsest first.
    roi : tuple of int
        (x0, y0, x1, y1): the left-image box whose edgels were matched.
    work : float
        Deterministic work count in nominal seconds: pixels filtered, edgels
        found and candidate pairs compared, weighted by the WORK_PER_* constants.
    seconds : float
        Wall time of the whole match (seconds).
    """

    matches: Matches
    disparity: np.ndarray
    channels: tuple[ChannelDiagnostics, ...]
    roi: tuple[int, int, int, int]
    work: float
    seconds: float

    @property
    def matched_pixels(self) -> int:
        """Pixels of the region of interest that received a disparity."""
        x0, y0, x1, y1 = self.roi
        return int(np.count_nonzero(np.isfinite(self.disparity[y0:y1, x0:x1])))

    @property
    def density(self) -> float:
        """Matched pixels per pixel of the region of interest (Eq 5.2's d)."""
        x0, y0, x1, y1 = self.roi
        return self.matched_pixels / max(1, (x1 - x0) * (y1 - y0))

    @cached_property
    def dense(self) -> np.ndarray:
        """Nearest-neighbour fill of :attr:`disparity` (for pictures and probe points).

        All NaN when nothing matched.
        """
        return nearest_fill(self.disparity)


def prepare() -> None:
    """Load the matcher's compiled kernels now (numba; a few seconds to compile them
    on a fresh checkout, then cached), so that the first match is not charged for it.

    The first :func:`match_pair` of a process does this by itself; call it before
    timing one.  Later calls cost nothing.
    """
    kernels()


def nearest_fill(sparse: np.ndarray) -> np.ndarray:
    """Fill the NaNs of ``sparse`` with the value of the nearest finite pixel."""
    known = np.isfinite(sparse)
    if not known.any():
        return np.full(sparse.shape, np.nan, dtype=np.float32)
    _, labels = cv2.distanceTransformWithLabels(
        (~known).view(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    # With DIST_LABEL_PIXEL the zero pixels are labelled 1..n in raster order.
    values = sparse[known].astype(np.float32)
    return values[labels - 1]


def match_pair(
    left: np.ndarray,
    right: np.ndarray,
    *,
    channels: Sequence[Sequence[float]],
    search: float = 64.0,
    min_disparity: float = 0.0,
    vertical: int = 0,
    gradient: float = 6.0,
    orientation: float = 10.0,
    intensity: float = 6.0,
    refine: float = 2.0,
    reach: float = 12.0,
    continuity: bool = True,
    roi: tuple[int, int, int, int] | None = None,
) -> MatchResult:
    """Match the edgels of a rectified stereo pair, coarse to fine.

    Parameters
    ----------
    left, right : ndarray, shape (H, W) or (H, W, 3)
        Rectified views, intensities 0-255; RGB is converted to gray.
    channels : sequence of (sigma, low, high)
        Edge-detection parameters per channel, coarsest first (thesis table
        5.1): sigma in pixels (0.1-5.0), low and high hysteresis thresholds in
        intensity/pixel (0-255, low <= high).
    search : float
        Initial search window (pixels, table 5.1: 1-200): the largest disparity
        considered.
    min_disparity : float
        Smallest disparity considered (pixels).
    vertical : int
        Vertical position tolerance (pixels, table 5.1: 1-3; 0 = same row only).
        Rows other than the edgel's own are searched only for edgels without a
        similar partner on their row.  The default 0 suits exactly rectified
        pairs such as the Middlebury scenes; the thesis's hand-rectified
        photographs needed 1-3.
    gradient : float
        Gradient similarity threshold: largest difference of gradient
        magnitudes (intensity/pixel, table 5.1: 1-50).
    orientation : float
        Orientation similarity threshold: largest difference of gradient
        directions (degrees, table 5.1: <= 30).
    intensity : float
        Side similarity threshold (intensity, 0-255): the blurred intensities
        just left and just right of the two edgels (``Edgels.side_left``,
        ``side_right``) must each agree within this; 0 disables the test.  Not
        in the thesis: it halves the gross errors on textured real scenes.
    refine : float
        Half-width (pixels) of the window around a coarser channel's predicted
        disparity.
    reach : float
        A prediction counts only within this distance (pixels) of a coarser
        match; farther edgels search the initial window.
    continuity : bool
        Resolve ambiguities by figural continuity along chains.
    roi : (x0, y0, x1, y1), optional
        Box of the left image whose edgels are matched (the rest is context,
        e.g. the left margin a tile needs); default the whole image.

    Returns
    -------
    MatchResult
    """
    start = time.perf_counter()
    lg, rg = as_gray(left), as_gray(right)
    if lg.shape != rg.shape:
        raise StereoInputError(f"left view is {lg.shape}, right view is {rg.shape}: sizes differ")
    if not channels:
        raise StereoInputError("no channels: give at least one (sigma, low, high)")
    if not (search > min_disparity >= 0):
        raise StereoInputError(
            f"search window {search} px must exceed min_disparity {min_disparity} >= 0"
        )
    if vertical < 0 or gradient <= 0 or orientation <= 0 or refine < 0 or intensity < 0:
        raise StereoInputError(
            "matcher options need vertical >= 0, gradient > 0, orientation > 0, refine >= 0, "
            "intensity >= 0")
    h, w = lg.shape
    x0, y0, x1, y1 = roi if roi is not None else (0, 0, w, h)
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise StereoInputError(f"roi {roi} is not inside the {w}x{h} image")

    sparse = np.full((h, w), np.nan, dtype=np.float32)
    flat = sparse.ravel()
    parts: list[tuple[np.ndarray, ...]] = []
    # The matches so far as prediction keys (y * stride + x), sorted, and their
    # disparities (stereo._kernels.record keeps them).
    known_keys, known_d = np.empty(0), np.empty(0, np.float32)
    stride = 4.0 * (w + reach + 4)
    diags: list[ChannelDiagnostics] = []
    work = 0.0
    f32 = np.float32
    compiled = kernels()
    t0 = time.perf_counter()
    views = detect_channels(lg, rg, channels, roi=(x0, y0, x1, y1))
    # Detection is shared: each channel's time is its share of it plus its matching.
    detect_share = (time.perf_counter() - t0) / len(views)
    for k, (channel, (le, re)) in enumerate(zip(channels, views)):
        sigma, low, high = (float(v) for v in channel)
        t0 = time.perf_counter() - detect_share
        n = len(le)
        if vertical:
            lo, hi, predicted = compiled.windows(
                known_keys, known_d, le.y, le.x, float(reach), stride, f32(min_disparity),
                f32(search), f32(refine))
            d, status, pairs, resolved = _match_channel(
                le, re, lo, hi, vertical=vertical, gradient=gradient, orientation=orientation,
                intensity=intensity, width=w, continuity=continuity,
            )
            mx, my, mcol, md, known_keys, known_d, tally = compiled.record(
                status, d, le.x, le.y, le.col, flat, w, stride, known_keys, known_d)
        else:
            # The whole channel in one compiled call (stereo._kernels.match_channel).
            (mx, my, mcol, md, known_keys, known_d, tally, predicted, pairs,
             resolved) = compiled.match_channel(
                le.x, le.y, le.col, _side_pairs(le), le.orientation, le.magnitude, le.chain,
                re.x, re.y, _side_pairs(re), re.orientation, re.magnitude, known_keys, known_d,
                float(reach), stride, f32(min_disparity), f32(search), f32(refine),
                f32(gradient), f32(orientation), f32(intensity), f32(SAME_FEATURE_PX),
                bool(continuity), flat, w)
        parts.append((mx, my, mcol, md, np.full(mx.size, k, np.int16)))
        channel_work = (2 * h * w * WORK_PER_PIXEL + (n + len(re)) * WORK_PER_EDGEL
                        + pairs * WORK_PER_PAIR)
        work += channel_work
        diags.append(ChannelDiagnostics(
            sigma=sigma, low=low, high=high, edgels=n, right_edgels=len(re),
            matched=mx.size, ambiguous=int(tally[_AMBIGUOUS]),
            dissimilar=int(tally[_DISSIMILAR]), resolved=int(resolved),
            predicted=int(predicted), pairs=int(pairs), seconds=time.perf_counter() - t0,
            work=channel_work,
        ))
    cols = [np.concatenate(c) for c in zip(*parts)]
    matches = Matches(*cols)
    if CROSS and len(parts) > 1 and parts[-1][0].size:
        # A coarse match contradicted by the finest channel next to it is dropped
        # from the map (it stays in ``matches``, the record of what each channel found).
        # Channels are concatenated in order: the coarse matches come first.
        nc = len(matches) - parts[-1][0].size
        fine = parts[-1]
        compiled.cross_check(matches.x[:nc], matches.y[:nc], matches.col[:nc],
                             matches.disparity[:nc], fine[0], fine[1], fine[3], w,
                             4.0 * (w + CROSS_REACH + 4), CROSS_REACH, CROSS, flat)
    return MatchResult(
        matches=matches, disparity=sparse, channels=tuple(diags), roi=(x0, y0, x1, y1),
        work=work, seconds=time.perf_counter() - start,
    )


_DISSIMILAR, _MATCHED, _AMBIGUOUS = 0, 1, 2
# A coarse match whose finest-channel neighbours (within CROSS_REACH px on its
# row or the next) put the surface more than CROSS px away is dropped from the map.
CROSS = 1.0
CROSS_REACH = 3.0


def _candidate_pairs(
    keys: np.ndarray, lx: np.ndarray, ly: np.ndarray, lo: np.ndarray, hi: np.ndarray,
    stride: float, rows: Sequence[int], subset: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(left index, right index, row offset) of every right edgel in the windows of ``subset``.

    The row offset is None when ``rows`` holds only the edgel's own row
    (``stereo._kernels.own_row_pairs`` is the fast path for all edgels on their own row).
    """
    starts, counts, lefts, offsets = [], [], [], []
    x, y, a, b = lx[subset], ly[subset], lo[subset], hi[subset]
    for dv in rows:
        row = (y + dv) * stride + x
        s = keys.searchsorted(row - b, side="left")
        e = keys.searchsorted(row - a, side="right")
        starts.append(s)
        counts.append(np.maximum(e - s, 0))
        lefts.append(subset)
        offsets.append(np.full(subset.size, dv, dtype=np.int8))
    c_all = np.concatenate(counts)
    total = int(c_all.sum())
    li = np.concatenate(lefts).repeat(c_all)
    # Pair k of window j is right edgel starts[j] + (k - first pair of window j).
    ri = np.arange(total)
    ri += (np.concatenate(starts) - (c_all.cumsum() - c_all)).repeat(c_all)
    if not any(rows):
        return li, ri, None
    dv = np.concatenate(offsets).repeat(c_all)
    return li, ri, dv


def _similar(
    le: Edgels, re: Edgels, li: np.ndarray, ri: np.ndarray, dv: np.ndarray | None,
    gradient: float, orientation: float, intensity: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pairs passing both similarity thresholds, their disparity and cost.

    ``dv`` is each pair's row offset, None if all are on the left edgel's row.
    """
    # The tests one after the other, most selective first, each on the pairs the
    # previous ones passed (the same pairs as testing all at once).  take() and
    # nonzero() rather than fancy and boolean indexing: several times faster on
    # random masks.
    if intensity > 0:
        if le.sides is not None and re.sides is not None:
            # Both sides at once: (left, right) as complex64, compared as float pairs.
            gap = le.sides.take(li)
            gap -= re.sides.take(ri)
            gap = gap.view(np.float32)
            both = np.abs(gap, out=gap) <= intensity
            ok = both.view(np.uint16) == 0x0101
        else:
            gap = le.side_left.take(li)
            gap -= re.side_left.take(ri)
            ok = np.abs(gap, out=gap) <= intensity
            gap = le.side_right.take(li)
            gap -= re.side_right.take(ri)
            ok &= np.abs(gap, out=gap) <= intensity
        keep = ok.nonzero()[0]
        li, ri = li.take(keep), ri.take(keep)
        if dv is not None:
            dv = dv.take(keep)
    # Orientation and magnitude together on the few pairs left.
    dang = _angle_difference(le.orientation.take(li), re.orientation.take(ri))
    dmag = le.magnitude.take(li)
    dmag -= re.magnitude.take(ri)
    np.abs(dmag, out=dmag)
    ok = dang <= orientation
    ok &= dmag <= gradient
    keep = ok.nonzero()[0]
    li, ri = li.take(keep), ri.take(keep)
    d = le.x.take(li)
    d -= re.x.take(ri)
    cost = dmag.take(keep)
    cost /= gradient
    dang = dang.take(keep)
    dang /= orientation
    cost += dang
    if dv is None:
        return li, ri, d, cost
    dv = dv.take(keep).astype(np.float32)
    if (dv != 0).any():
        # A partner on another row is moved along its contour back to the left
        # row, so one slanted contour seen on three rows gives one disparity.
        gxr = re.gx[ri]
        slope = np.clip(re.gy[ri] / np.where(np.abs(gxr) > 1e-6, gxr, 1e-6), -2.0, 2.0)
        d = d - slope * dv
    cost = cost + 0.5 * np.abs(dv)
    return li, ri, d.astype(np.float32), cost


def _angle_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| wrapped to [0, 180] degrees, for directions in (-180, 180].

    Bit for bit ``|(a - b + 180) % 360 - 180|``: the difference lies in
    (-360, 360), so one conditional 360 replaces the (slow) float remainder.
    """
    u = a - b
    u += np.float32(180.0)
    np.subtract(u, np.float32(360.0), out=u, where=u >= 360.0)
    np.add(u, np.float32(360.0), out=u, where=u < 0.0)
    u -= np.float32(180.0)
    return np.abs(u, out=u)


def _filled(n: int, value, dtype) -> np.ndarray:
    """``np.full(n, value, dtype)`` without its Python-level wrapper."""
    a = np.empty(n, dtype=dtype)
    a.fill(value)
    return a


def _match_channel(
    le: Edgels, re: Edgels, lo: np.ndarray, hi: np.ndarray, *, vertical: int, gradient: float,
    orientation: float, intensity: float, width: int, continuity: bool,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Disparity and status of every left edgel; number of pairs compared and resolved."""
    n = len(le)
    disp = _filled(n, np.nan, np.float32)
    status = np.zeros(n, dtype=np.int8)  # _DISSIMILAR
    if n == 0 or len(re) == 0:
        return disp, status, 0, 0
    # Right edgels are sorted by (row, x): one key orders them along the rows.
    stride = 4.0 * (width + 2.0 * float(hi.max()) + 4.0)
    keys = re.y * stride
    keys += re.x
    # The edgel's own row first; the vertical tolerance is spent only on edgels
    # that find no similar partner there.
    f32 = np.float32
    li, ri, d, cost, total = kernels().own_row_pairs(
        le.x, le.y, lo, hi, keys, stride, _side_pairs(le), _side_pairs(re), le.orientation,
        re.orientation, le.magnitude, re.magnitude, re.x, f32(gradient), f32(orientation),
        f32(intensity))
    if vertical:
        found = np.zeros(n, dtype=bool)
        found[li] = True
        rest = (~found).nonzero()[0]
        rows = [v for v in range(-vertical, vertical + 1) if v]
        lx = le.x.astype(np.float64)
        ly = le.y.astype(np.float64)
        li2, ri2, dv2 = _candidate_pairs(keys, lx, ly, lo, hi, stride, rows, rest)
        total += li2.size
        li2, ri2, d2, cost2 = _similar(le, re, li2, ri2, dv2, gradient, orientation, intensity)
        li, ri = np.concatenate([li, li2]), np.concatenate([ri, ri2])
        d, cost = np.concatenate([d, d2]), np.concatenate([cost, cost2])
    if li.size == 0:
        return disp, status, total, 0
    # Per left edgel its first cheapest pair, unique if its partners' disparities
    # (and those of the left edgels its partner is acceptable to) agree; figural
    # continuity; one right edgel per left row (stereo._kernels.decide).
    disp, status, resolved = kernels().decide(li, ri, d, cost, le.chain, le.y, re.y, len(re),
                                    f32(SAME_FEATURE_PX), continuity)
    return disp, status, total, resolved


def _side_pairs(e: Edgels) -> np.ndarray:
    """(n, 2) float32: each edgel's left and right side intensity."""
    if e.sides is not None:
        return e.sides.view(np.float32).reshape(-1, 2)
    return np.stack([e.side_left, e.side_right], axis=1).astype(np.float32)
