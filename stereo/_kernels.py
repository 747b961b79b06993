"""Compiled loops (numba) of the edgel detector and the matcher.

Each kernel does in one pass what the whole-array numpy code it replaced did
in dozens of calls, with the same arithmetic in the same precision and order,
so that every output is bit for bit what that code gave (numpy 2 computes a
float32 array with a Python float in float32: the kernels take such constants
as float32 to do the same).  Compiled once per machine and cached beside this
file (``cache=True``); nothing here imports the rest of TEACHER.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _mag(dx, dy, at):
    gx = np.float32(dx[at])
    gy = np.float32(dy[at])
    gx = gx * gx
    gy = gy * gy
    return np.sqrt(gx + gy)


# glibc 2.36's atan2f (sysdeps/ieee754/flt-32, from fdlibm), for the reduction of
# |y/x| to atanf's polynomial: per j, how many of 7/16, 11/16, 19/16 and 39/16
# |y/x| reaches, t -> (P t + Q) / (C t + D) and atan of that breakpoint as hi + lo.
_ATAN_P = np.array([1.0, 2.0, 1.0, 1.0, 0.0], np.float32)
_ATAN_Q = np.array([0.0, -1.0, -1.0, -1.5, -1.0], np.float32)
_ATAN_C = np.array([0.0, 1.0, 1.0, 1.5, 1.0], np.float32)
_ATAN_D = np.array([1.0, 2.0, 1.0, 1.0, 0.0], np.float32)
_ATAN_HI = np.array([0.0, 4.6364760399e-01, 7.8539812565e-01, 9.8279368877e-01,
                     1.5707962513e+00], np.float32)
_ATAN_LO = np.array([0.0, 5.0121582440e-09, 3.7748947079e-08, 3.4473217170e-08,
                     7.5497894159e-08], np.float32)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _atan2f(y, x):
    """``np.arctan2(y, x)`` of float32 y, x whose values are int16 integers, bit for bit.

    The same float32 operations in the same order as glibc's atan2f and atanf (the
    libm numba calls), with atanf's five argument ranges chosen by table instead of
    by branches, and the special cases of int16 inputs (y or x zero) by selects.
    Checked against ``np.arctan2`` on all 2^32 int16 pairs (scratch check, issue 14
    session 9 note); other inputs (fractions, |y/x| beyond 2^25 or below 2^-29)
    take branches of glibc this does not have.
    """
    f32 = np.float32
    ax = abs(x)
    ay = abs(y)
    t = ay / ax
    j = (np.int64(t >= f32(0.4375)) + np.int64(t >= f32(0.6875))
         + np.int64(t >= f32(1.1875)) + np.int64(t >= f32(2.4375)))
    r = (_ATAN_P[j] * t + _ATAN_Q[j]) / (_ATAN_C[j] * t + _ATAN_D[j])
    z = r * r
    w = z * z
    s1 = z * (f32(3.3333334327e-01) + w * (f32(1.4285714924e-01) + w * (
        f32(9.0908870101e-02) + w * (f32(6.6610731184e-02) + w * (
            f32(4.9768779427e-02) + w * f32(1.6285819933e-02))))))
    s2 = w * (f32(-2.0000000298e-01) + w * (f32(-1.1111110449e-01) + w * (
        f32(-7.6918758452e-02) + w * (f32(-5.8335702866e-02) + w * f32(-3.6531571299e-02)))))
    a = _ATAN_HI[j] - ((r * (s1 + s2) - _ATAN_LO[j]) - r)
    pi = f32(3.1415927410e+00)
    a = f32(1.5707963705e+00) if ax == 0 else a
    a = pi - (a - f32(-8.7422776573e-08)) if x < 0 else a
    a = -a if y < 0 else a
    return (pi if x < 0 else f32(0.0)) if ay == 0 else a


@njit(cache=True, nogil=True)
def _magnitudes(rdx, rdy, out):
    """``out[1 + j] = dx² + dy²`` of one row, as OpenCV's int (wrapping past 2^31)."""
    for j in range(rdx.size):
        a = np.int64(rdx[j])
        b = np.int64(rdy[j])
        out[j + 1] = np.int32(a * a + b * b)


@njit(cache=True, nogil=True)
def _suppress(rdx, rdy, prv, cur, nxt, low, high, marks, code):
    """OpenCV's non-maximum suppression of one row, without branches (so it vectorises).

    prv, cur, nxt : squared magnitudes of the rows above, at and below, padded
        by one zero column on each side
    Writes ``code`` (0 no edge, 1 weak: above ``low``, 2 strong: above ``high``)
    and ``marks`` as Canny's map (1 can not be an edge, 0 might be, 2 is).
    """
    for j in range(rdx.size):
        m = cur[j + 1]
        xs = np.int32(rdx[j])
        ys = np.int32(rdy[j])
        x = np.int32(abs(xs))
        y = np.int32(abs(ys) << 15)
        # tan(22.5°) and tan(67.5°) in OpenCV's fixed point (15 fraction bits).
        tg22x = np.int32(x * 13573)
        tg67x = np.int32(tg22x + (x << 16))
        along_x = (m > cur[j]) & (m >= cur[j + 2])
        along_y = (m > prv[j + 1]) & (m >= nxt[j + 1])
        falling = (m > prv[j]) & (m > nxt[j + 2])
        rising = (m > prv[j + 2]) & (m > nxt[j])
        opposite = (xs ^ ys) < 0
        horizontal = y < tg22x
        vertical = y > tg67x
        diagonal = (rising & opposite) | (falling & (opposite ^ True))
        peak = (horizontal & along_x) | (
            (horizontal ^ True) & ((vertical & along_y) | ((vertical ^ True) & diagonal)))
        weak = np.uint8(peak & (m > low))
        strong = np.uint8(peak & (m > high))
        code[j] = weak + strong
        marks[j] = np.uint8(1) - weak + strong + strong


@njit(cache=True, nogil=True)
def edges_of(dx, dy, lows, highs, inner, firsts, lasts, marks, found, stack, edges):
    """The edges of the canvas: OpenCV's Canny (L2 gradient) on given gradients, exactly.

    dx, dy : int16 gradients (2-D, C order); outside them reads as zero
    lows, highs : per row, OpenCV's integer thresholds on dx² + dy² (floor of
        the squared thresholds)
    inner, firsts, lasts : per row, whether its edges are kept (not a band's
        first or last row) and the columns whose edges are dropped
    marks : uint8 work array of at least (rows + 2) * (columns + 2)
    found, stack : int32 work arrays of at least rows * columns
    edges : uint8 (2-D, as dx), written 255 on the kept edges, 0 elsewhere

    Non-maximum suppression compares the integer squared magnitudes along the
    gradient's sector (OpenCV's fixed-point tan 22.5° test); a peak above
    ``low`` is weak, above ``high`` strong, and a weak peak 8-connected through
    weak peaks to a strong one is an edge (the hysteresis).  Returns the number
    of kept edges; their canvas indices are ``found[:n]``, in raster order.

    Identical to ``cv2.Canny`` with one thread (then IPP's Canny) and with several
    for thresholds up to 2047 intensity/px and |dx|, |dy| up to 27000 (images of
    0-255 give at most 2040): beyond, those two disagree with each other (OpenCV
    clips the thresholds, IPP does not; OpenCV's int sector test overflows), and
    this follows the multi-threaded one.
    """
    H, W = dx.shape
    P = W + 2
    mk = marks[:(H + 2) * P]
    mk[:P] = 1
    mk[(H + 1) * P:] = 1
    ring = np.zeros((3, P), np.int32)
    code = np.empty(W, np.uint8)
    if H > 0:
        _magnitudes(dx[0], dy[0], ring[1])
    nc = 0
    above, at_row, below = 0, 1, 2
    for i in range(H):
        nxt = ring[below]
        if i + 1 < H:
            _magnitudes(dx[i + 1], dy[i + 1], nxt)
        else:
            nxt[:] = 0
        row = (i + 1) * P + 1
        _suppress(dx[i], dy[i], ring[above], ring[at_row], nxt, np.int32(lows[i]),
                  np.int32(highs[i]), mk[row:row + W], code)
        mk[row - 1] = 1
        mk[row + W] = 1
        above, at_row, below = at_row, below, above
        # The peaks of the row, in order (a store for every pixel, no branch).
        for j in range(W):
            found[nc] = row + j
            nc += code[j] != 0
    # Hysteresis: grow every strong peak through the weak ones (8-connected).
    top = 0
    for q in range(nc):
        at = found[q]
        stack[top] = at
        top += mk[at] == 2
    while top > 0:
        top -= 1
        at = stack[top]
        for o in (-1, 1, -P - 1, -P, -P + 1, P - 1, P, P + 1):
            if mk[at + o] == 0:
                mk[at + o] = 2
                stack[top] = at + o
                top += 1
    fe = edges.ravel()
    fe[:] = 0
    k = 0
    r = 0
    for q in range(nc):
        at = found[q]
        while at >= (r + 2) * P:
            r += 1
        c = at - (r + 1) * P - 1
        if mk[at] == 2 and inner[r] and c != firsts[r] and c != lasts[r]:
            i = r * W + c
            fe[i] = 255
            found[k] = i
            k += 1
    return k


@njit(cache=True, nogil=True, error_model="numpy")
def edgel_points(found, n, dx, dy, blurred, labels, r0s, ws, c0s, chains, reaches, y0s, y1s,
                 x0s, x1s):
    """The edgels of every band of the canvas (raster order): what edgels._detect gathers.

    found, n : the canvas indices of the edges (raster order), ``found[:n]``
        (what :func:`edges_of` returns)
    dx, dy, blurred, labels : the canvas arrays (2-D, C order)
    r0s, ws, c0s, chains, reaches : per band, first canvas row, image width,
        first filtered column, whether chains are labelled, side reach (px)
    y0s, y1s, x0s, x1s : per band, the rows [y0, y1) (of the band) and columns
        [x0, x1) whose edges are edgels

    Returns x, y, col, y_sub, gx, gy, mag (intensity/px), orientation (degrees),
    chain, sides (n, 2) and the first edgel of each band (bounds, bands + 1).
    """
    nb = r0s.size
    W = dx.shape[1]
    fdx = dx.ravel()
    fdy = dy.ravel()
    fbl = blurred.ravel()
    flab = labels.ravel()
    x = np.empty(n, np.float32)
    y = np.empty(n, np.int32)
    col = np.empty(n, np.int32)
    y_sub = np.empty(n, np.float32)
    gxo = np.empty(n, np.float32)
    gyo = np.empty(n, np.float32)
    mago = np.empty(n, np.float32)
    ori = np.empty(n, np.float32)
    chain = np.empty(n, np.int32)
    sides = np.empty((n, 2), np.float32)
    bounds = np.empty(nb + 1, np.int64)
    half = np.float32(0.5)
    two = np.float32(2.0)
    tiny = np.float32(1e-3)
    # tan(22.5 deg), as float32 (numpy multiplied a float32 array by the Python float).
    tan = np.float32(0.41421356)
    # numpy's degrees() of a float32: times 180f / pi_f, in float32.
    deg = np.float32(180.0) / np.float32(3.141592653589793)
    # numpy divided by 16; times 1/16 is the same, exactly.
    sixteenth = np.float32(0.0625)
    k = 0
    q = 0
    for b in range(nb):
        bounds[b] = k
        r0 = r0s[b]
        c0 = c0s[b]
        last = ws[b] - 1
        reach = reaches[b]
        for r in range(r0 + y0s[b], r0 + y1s[b]):
            base = r * W
            start = base + x0s[b]
            end = base + x1s[b]
            while q < n and found[q] < start:
                q += 1
            while q < n and found[q] < end:
                at = np.int64(found[q])
                q += 1
                c = at - base
                gx = np.float32(fdx[at])
                gy = np.float32(fdy[at])
                mag = np.sqrt(gx * gx + gy * gy)
                ax = abs(gx)
                ay = abs(gy)
                # The NMS axis: 0 horizontal, 1 vertical, 2 falling, 3 rising diagonal.
                if not (ay > ax * tan):
                    sx, sy, step = 1.0, 0.0, 1
                elif ax <= ay * tan:
                    sx, sy, step = 0.0, 1.0, W
                elif gx * gy <= 0:
                    sx, sy, step = -1.0, 1.0, W - 1
                else:
                    sx, sy, step = 1.0, 1.0, W + 1
                before = _mag(fdx, fdy, at - step)
                after = _mag(fdx, fdy, at + step)
                denom = before - two * mag + after
                s = np.float32(0.0)
                if denom < 0:
                    s = ((before - after) * half) / denom
                s = min(max(s, -half), half)
                slope = gy / (gx if ax > tiny else tiny)
                slope = min(max(slope, -two), two)
                dxrow = sy * np.float64(slope)
                dxrow += sx
                dxrow *= np.float64(s)
                dxrow = min(max(dxrow, -1.0), 1.0)
                lx = c - c0
                xv = np.float32(np.float64(lx) + dxrow)
                if c0:
                    xv = xv + np.float32(c0)
                x[k] = xv
                yy = r - r0
                y[k] = yy
                col[k] = c
                y_sub[k] = np.float32(np.float64(s) * sy + np.float64(yy))
                ori[k] = _atan2f(gy, gx) * deg
                gxo[k] = gx * sixteenth
                gyo[k] = gy * sixteenth
                mago[k] = mag * sixteenth
                chain[k] = flab[at] if chains[b] else -1
                sides[k, 0] = fbl[at - min(lx, reach)]
                sides[k, 1] = fbl[at + min(last - c, reach)]
                k += 1
    bounds[nb] = k
    return (x[:k], y[:k], col[:k], y_sub[:k], gxo[:k], gyo[:k], mago[:k], ori[:k], chain[:k],
            sides[:k], bounds)



@njit(cache=True, nogil=True, inline="always")
def _first_true(a, v, p, right):
    """First index of non-decreasing ``a`` with ``a[i] > v`` (``right``) or ``a[i] >= v``,
    searched outwards from ``p`` (cheap when ``p``, the previous answer, is close)."""
    n = a.size
    p = min(max(p, 0), n)
    if p < n and ((a[p] <= v) if right else (a[p] < v)):
        lo = p + 1
        hi = lo
        step = 1
        while hi < n and ((a[hi] <= v) if right else (a[hi] < v)):
            lo = hi + 1
            hi += step
            step *= 2
        hi = min(hi, n)
    else:
        hi = p
        lo = p
        step = 1
        while lo > 0 and ((a[lo - 1] > v) if right else (a[lo - 1] >= v)):
            hi = lo - 1
            lo -= step
            step *= 2
        lo = max(lo, 0)
    while lo < hi:
        mid = (lo + hi) >> 1
        if (a[mid] <= v) if right else (a[mid] < v):
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True, inline="always")
def _replay(keys, v, last, prev, right, top, bottom, hints):
    """One query of numpy's ``searchsorted`` (npy_binsearch) in a run of queries.

    The right edgels' keys are only almost sorted (a sub-pixel x may cross its
    neighbour's), and numpy starts each query of a run from the bounds the
    previous one ended with: [prev, len) after a smaller query ``last``, else
    [0, prev + 1).  Where a query lands can depend on that, so this returns
    exactly what numpy returns.  Fast path: with ``top`` the running maximum
    and ``bottom`` the running minimum from the end of the keys, the keys
    holding at least ``v`` (more than ``v``, ``right``) form one run at the end
    exactly when both envelopes cross ``v`` at the same index T; then any
    binary search over [lo, hi) returns T clipped to [lo, hi].  Otherwise
    numpy's search is replayed step by step.  ``hints`` (2,) keeps the two
    envelope answers of the previous query to search outwards from.
    """
    n = keys.size
    if (last <= v) if right else (last < v):
        lo, hi = prev, n
    else:
        lo, hi = 0, min(prev + 1, n)
    t = _first_true(top, v, hints[0], right)
    hints[0] = t
    u = _first_true(bottom, v, hints[1], right)
    hints[1] = u
    if t == u:
        return min(max(t, lo), hi)
    while lo < hi:
        mid = lo + ((hi - lo) >> 1)
        if (keys[mid] <= v) if right else (keys[mid] < v):
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def _similar_pairs(j, k, starts, ends, lx, lsides, rsides, lori, rori, lmag, rmag, rx, gradient,
                   orientation, intensity, li, ri, dd, cc):
    """own_row_pairs' pairs of left edgels j, j + 1, ... written from ``k`` on, while
    they fit; returns the first edgel not done and the new ``k``."""
    n = lx.size
    cap = li.size
    f180 = np.float32(180.0)
    f360 = np.float32(360.0)
    sides = intensity > 0
    while j < n:
        s = starts[j]
        e = ends[j]
        if e <= s:
            j += 1
            continue
        if k + (e - s) > cap:
            break
        ls0 = lsides[j, 0]
        ls1 = lsides[j, 1]
        lo_j = lori[j]
        lm = lmag[j]
        x = lx[j]
        # Every pair is written and kept (k advances) only if it passes: no branch
        # on the tests.
        for r in range(s, e):
            ok = True
            if sides:
                ok = (abs(ls0 - rsides[r, 0]) <= intensity) & (abs(ls1 - rsides[r, 1]) <= intensity)
            u = lo_j - rori[r]
            u += f180
            u = u - f360 if u >= f360 else u
            u = u + f360 if u < 0 else u
            u -= f180
            dang = abs(u)
            dmag = abs(lm - rmag[r])
            ok = ok & (dang <= orientation) & (dmag <= gradient)
            li[k] = j
            ri[k] = r
            dd[k] = x - rx[r]
            cc[k] = dmag / gradient + dang / orientation
            k += ok
        j += 1
    return j, k


@njit(cache=True, nogil=True)
def own_row_pairs(lx, ly, lo, hi, keys, stride, lsides, rsides, lori, rori, lmag, rmag, rx,
                  gradient, orientation, intensity):
    """The similar pairs of every left edgel with the right edgels in its window on its row.

    What matching._own_row_pairs then matching._similar computed: pairs in order of
    left edgel, then right edgel; ``keys`` are the right edgels' ``y * stride + x``;
    ``lsides``/``rsides`` are (n, 2) left and right side intensities; thresholds
    are float32 (``intensity`` 0 skips the side test).

    Returns left index, right index, disparity, cost (of the similar pairs) and the
    number of pairs compared.
    """
    n = lx.size
    cap = 4 * n + 16
    li = np.empty(cap, np.int64)
    ri = np.empty(cap, np.int64)
    dd = np.empty(cap, np.float32)
    cc = np.empty(cap, np.float32)
    k = 0
    total = 0
    # numpy's two searchsorted runs (window starts, window ends), replayed: the
    # envelopes of the keys, and each run's previous query and answer.
    nk = keys.size
    top = np.empty(nk)
    bottom = np.empty(nk)
    m = -np.inf
    for i in range(nk):
        m = max(m, keys[i])
        top[i] = m
    m = np.inf
    for i in range(nk - 1, -1, -1):
        m = min(m, keys[i])
        bottom[i] = m
    s_hints = np.zeros(2, np.int64)
    e_hints = np.zeros(2, np.int64)
    s_last, s = 0.0, nk
    e_last, e = 0.0, nk
    # The windows first, then the pairs: no array is replaced inside the loops
    # (numba counts references of a replaced array on every turn).
    starts = np.empty(n, np.int64)
    ends = np.empty(n, np.int64)
    for j in range(n):
        row = np.float64(ly[j]) * stride
        row += np.float64(lx[j])
        qs = row - np.float64(hi[j])
        qe = row - np.float64(lo[j])
        if j == 0:
            # The first query of a run searches all keys: [0, len).
            s_last, e_last = qs, np.inf
        s = _replay(keys, qs, s_last, s, False, top, bottom, s_hints)
        e = _replay(keys, qe, e_last, e, True, top, bottom, e_hints)
        s_last, e_last = qs, qe
        starts[j] = s
        ends[j] = e
        if e > s:
            total += e - s
    j = 0
    while True:
        j, k = _similar_pairs(j, k, starts, ends, lx, lsides, rsides, lori, rori, lmag, rmag,
                              rx, gradient, orientation, intensity, li, ri, dd, cc)
        if j == n:
            break
        # Out of room for edgel j's pairs: grow (rare).
        cap = 2 * cap + (ends[j] - starts[j])
        li2 = np.empty(cap, np.int64)
        ri2 = np.empty(cap, np.int64)
        dd2 = np.empty(cap, np.float32)
        cc2 = np.empty(cap, np.float32)
        li2[:k] = li[:k]
        ri2[:k] = ri[:k]
        dd2[:k] = dd[:k]
        cc2[:k] = cc[:k]
        li, ri, dd, cc = li2, ri2, dd2, cc2
    return li[:k], ri[:k], dd[:k], cc[:k], total


@njit(cache=True, nogil=True)
def decide(li, ri, d, cost, chain, ly, ry, nr, same, continuity):
    """Disparity and status of every left edgel from its similar pairs, and how many
    ambiguities figural continuity resolved: matching._match_channel after the pairs.

    chain, ly : the left edgels' chain ids and rows; ry : the right edgels' rows;
    nr : number of right edgels; same : SAME_FEATURE_PX as float32.
    Status 0 dissimilar, 1 matched, 2 ambiguous.
    """
    n = chain.size
    disp = np.full(n, np.nan, np.float32)
    status = np.zeros(n, np.int8)
    partner = np.full(n, -1, np.int64)
    # In one pass over the pairs: per left edgel its first cheapest pair and the
    # range of its pairs' disparities; per right edgel the range of its pairs'.
    best = np.full(n, -1, np.int64)
    top = np.full(n, -np.inf, np.float32)
    bottom = np.full(n, np.inf, np.float32)
    r_top = np.full(nr, -np.inf, np.float32)
    r_bottom = np.full(nr, np.inf, np.float32)
    # The pairs of a left edgel come one after another (own_row_pairs' order): over
    # each run of them its state is kept in registers, with the same comparisons
    # in the same order (no disparity is NaN: max and min are the comparisons they
    # replace).
    m = li.size
    p = 0
    while p < m:
        o = li[p]
        b = best[o]
        cb = cost[b] if b >= 0 else np.float32(0.0)
        t = top[o]
        u = bottom[o]
        while p < m and li[p] == o:
            v = d[p]
            c = cost[p]
            r = ri[p]
            take = (b < 0) | (c < cb)
            b = p if take else b
            cb = c if take else cb
            t = max(t, v)
            u = min(u, v)
            r_top[r] = max(r_top[r], v)
            r_bottom[r] = min(r_bottom[r], v)
            p += 1
        best[o] = b
        top[o] = t
        bottom[o] = u
    for o in range(n):
        b = best[o]
        if b < 0:
            continue
        pr = ri[b]
        partner[o] = pr
        ok = (top[o] - bottom[o] <= same) & (r_top[pr] - r_bottom[pr] <= same)
        disp[o] = d[b] if ok else disp[o]
        status[o] = np.int8(2 - np.int8(ok))
    resolved = 0
    if continuity:
        resolved = _continuity(li, ri, d, cost, chain, disp, status, partner, same)
    _one_to_one(ly, ry, disp, status, partner)
    return disp, status, resolved


@njit(cache=True, nogil=True)
def _select(a, lo, hi, k):
    """The ``k``-th smallest (from 0) of ``a[lo:hi]``, which it reorders: quickselect
    (median-of-three pivot), insertion sort below 16 values."""
    target = lo + k
    hi -= 1
    while hi - lo >= 16:
        mid = (lo + hi) >> 1
        x, y, z = a[lo], a[mid], a[hi]
        if x > y:
            x, y = y, x
        if y > z:
            y = z
            if x > y:
                y = x
        pivot = y
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                t = a[i]
                a[i] = a[j]
                a[j] = t
                i += 1
                j -= 1
        # a[lo:j+1] <= pivot <= a[i:hi+1]; what lies between equals the pivot.
        if target <= j:
            hi = j
        elif target >= i:
            lo = i
        else:
            return a[target]
    for i in range(lo + 1, hi + 1):
        v = a[i]
        j = i
        while j > lo and v < a[j - 1]:
            a[j] = a[j - 1]
            j -= 1
        a[j] = v
    return a[target]


@njit(cache=True, nogil=True)
def _continuity(li, ri, d, cost, chain, disp, status, partner, same):
    n = chain.size
    # (An edgel is ambiguous only if it has pairs.)  Without branches on the
    # status here and below: half the edgels are matched, in no order.
    namb = 0
    nm = 0
    for o in range(n):
        namb += status[o] == 2
        nm += status[o] == 1
    if namb == 0 or nm == 0:
        return 0
    # Median disparity (the upper of two middles) of each chain's matched edgels,
    # for the chains holding an ambiguous edgel (no other is asked): the matched
    # disparities grouped by chain (a counting sort), each group's middle value
    # selected.
    cmin = chain.min()
    nc = chain.max() - cmin + 1
    table = np.full(nc, np.nan, np.float32)
    wanted = np.zeros(nc, np.bool_)
    first = np.zeros(nc + 1, np.int64)
    for o in range(n):
        c = chain[o] - cmin
        first[c + 1] += status[o] == 1
        wanted[c] |= status[o] == 2
    for c in range(nc):
        first[c + 1] += first[c]
    fill = first[:nc].copy()
    # One spare slot past the matched ones takes the others' (unread) writes.
    md = np.empty(nm + 1, np.float32)
    for o in range(n):
        c = chain[o] - cmin
        m = status[o] == 1
        md[fill[c] if m else nm] = disp[o]
        fill[c] += m
    for c in range(nc):
        a, b = first[c], first[c + 1]
        if b > a and wanted[c]:
            table[c] = _select(md, a, b, (b - a) // 2)
    # Per ambiguous edgel, among its pairs whose disparity agrees with the chain's
    # median: the first cheapest, and the spread of their disparities (each run
    # of an edgel's pairs in registers, the comparisons as one after another).
    best = np.full(n, -1, np.int64)
    top = np.full(n, -np.inf, np.float32)
    bottom = np.full(n, np.inf, np.float32)
    npairs = li.size
    p = 0
    while p < npairs:
        o = li[p]
        q = p
        while q < npairs and li[q] == o:
            q += 1
        if status[o] == 2:
            median = table[chain[o] - cmin]
            b = best[o]
            cb = cost[b] if b >= 0 else np.float32(0.0)
            t = top[o]
            u = bottom[o]
            for k in range(p, q):
                v = d[k]
                c = cost[k]
                agree = abs(median - v) <= same
                take = agree & ((b < 0) | (c < cb))
                b = k if take else b
                cb = c if take else cb
                t = max(t, v) if agree else t
                u = min(u, v) if agree else u
            best[o] = b
            top[o] = t
            bottom[o] = u
        p = q
    good = 0
    for o in range(n):
        b = best[o]
        if b >= 0 and top[o] - bottom[o] <= same:
            disp[o] = d[b]
            status[o] = 1
            partner[o] = ri[b]
            good += 1
    return good


@njit(cache=True, nogil=True)
def _one_to_one(ly, ry, disp, status, partner):
    """A right edgel claimed by two left edgels of one row goes to neither.

    Without branches on the status (half the edgels are matched, in no order):
    an edgel not matched counts into a spare last slot and changes nothing.
    """
    n = status.size
    nm = 0
    big = np.int64(1) << 40
    low = big
    high = -big
    most = 0
    for o in range(n):
        m = status[o] == 1
        pr = max(partner[o], 0)
        row = np.int64(ly[o]) - np.int64(ry[pr])
        low = min(low, row if m else big)
        high = max(high, row if m else -big)
        most = max(most, pr if m else 0)
        nm += m
    if nm < 2:
        return
    span = high - low + 1
    spare = (most + 1) * span
    count = np.zeros(spare + 1, np.int64)
    for o in range(n):
        m = status[o] == 1
        pr = max(partner[o], 0)
        at = pr * span + np.int64(ly[o]) - np.int64(ry[pr]) - low
        count[at if m else spare] += 1
    for o in range(n):
        m = status[o] == 1
        pr = max(partner[o], 0)
        at = pr * span + np.int64(ly[o]) - np.int64(ry[pr]) - low
        twice = m & (count[at if m else spare] > 1)
        status[o] = np.int8(2) if twice else status[o]
        disp[o] = np.float32(np.nan) if twice else disp[o]


@njit(cache=True, nogil=True, inline="always")
def _vote(keys, kd, c, q, reach, inf):
    """The disparity of match ``c`` if it lies within ``reach`` of ``q``, else +inf."""
    return kd[c] if abs(keys[c] - q) <= reach else inf


@njit(cache=True, nogil=True)
def predict(keys, kd, y, x, reach, stride):
    """matching._prediction: the lower median of the nearest coarser matches before and
    after each edgel on its row and the rows above and below (within ``reach``), +inf
    and False where none is near.  ``keys`` (sorted, at least one) and ``kd`` are the
    matches' ``row * stride + x`` and disparities.
    """
    n = y.size
    nk = keys.size
    pred = np.empty(n, np.float32)
    near = np.empty(n, np.bool_)
    inf = np.float32(np.inf)
    # Per row (above, own, below) the answer for the previous edgel: the edgels
    # come in raster order, so each walks a few keys from there (exactly
    # keys.searchsorted(q), the keys being sorted).
    h0 = 0
    h1 = 0
    h2 = 0
    last = nk - 1
    for j in range(n):
        base = np.float64(y[j]) * stride
        base += np.float64(x[j])
        q0 = base - stride
        q2 = base + stride
        while h0 < nk and keys[h0] < q0:
            h0 += 1
        while h0 > 0 and keys[h0 - 1] >= q0:
            h0 -= 1
        while h1 < nk and keys[h1] < base:
            h1 += 1
        while h1 > 0 and keys[h1 - 1] >= base:
            h1 -= 1
        while h2 < nk and keys[h2] < q2:
            h2 += 1
        while h2 > 0 and keys[h2 - 1] >= q2:
            h2 -= 1
        # The six votes (the nearest match before and after, per row; +inf where
        # none is within reach), sorted by a network of 12 exchanges without
        # branches; the votes within reach come first, in order.
        v0 = _vote(keys, kd, max(h0 - 1, 0), q0, reach, inf)
        v1 = _vote(keys, kd, min(h0, last), q0, reach, inf)
        v2 = _vote(keys, kd, max(h1 - 1, 0), base, reach, inf)
        v3 = _vote(keys, kd, min(h1, last), base, reach, inf)
        v4 = _vote(keys, kd, max(h2 - 1, 0), q2, reach, inf)
        v5 = _vote(keys, kd, min(h2, last), q2, reach, inf)
        count = ((v0 != inf) + (v1 != inf) + (v2 != inf) + (v3 != inf) + (v4 != inf)
                 + (v5 != inf))
        v1, v2 = min(v1, v2), max(v1, v2)
        v4, v5 = min(v4, v5), max(v4, v5)
        v0, v2 = min(v0, v2), max(v0, v2)
        v3, v5 = min(v3, v5), max(v3, v5)
        v0, v1 = min(v0, v1), max(v0, v1)
        v3, v4 = min(v3, v4), max(v3, v4)
        v2, v5 = min(v2, v5), max(v2, v5)
        v0, v3 = min(v0, v3), max(v0, v3)
        v1, v4 = min(v1, v4), max(v1, v4)
        v2, v4 = min(v2, v4), max(v2, v4)
        v1, v3 = min(v1, v3), max(v1, v3)
        v2, v3 = min(v2, v3), max(v2, v3)
        # The lower median of the votes within reach: the ((count - 1) // 2)-th.
        middle = (count - 1) // 2
        pred[j] = v0 if middle <= 0 else (v1 if middle == 1 else v2)
        near[j] = count > 0
        if count == 0:
            pred[j] = inf
    return pred, near


@njit(cache=True, nogil=True)
def windows(keys, kd, ly, lx, reach, stride, min_d, search, refine):
    """Search window [lo, hi] (px, float32) of every left edgel, and how many a
    prediction narrowed: ``refine`` around :func:`predict`'s answer, within
    [min_d, search], where a coarser match (``keys``, ``kd``, sorted; maybe
    none) is near; [min_d, search] elsewhere.  min_d, search, refine: float32.
    """
    n = ly.size
    lo = np.empty(n, np.float32)
    hi = np.empty(n, np.float32)
    lo[:] = min_d
    hi[:] = search
    predicted = 0
    if keys.size == 0:
        return lo, hi, predicted
    pred, near = predict(keys, kd, ly, lx, reach, stride)
    for j in range(n):
        if near[j]:
            predicted += 1
            a = pred[j] - refine
            lo[j] = a if a > min_d else min_d
            b = pred[j] + refine
            hi[j] = b if b < search else search
    return lo, hi, predicted


@njit(cache=True, nogil=True)
def _stable_sorted(keys, values):
    """``keys`` and ``values`` ordered by a stable sort of ``keys`` (insertion sort:
    the matches come in raster order, so the keys are almost sorted already)."""
    k = keys.copy()
    v = values.copy()
    for i in range(1, k.size):
        a = k[i]
        b = v[i]
        j = i
        while j > 0 and a < k[j - 1]:
            k[j] = k[j - 1]
            v[j] = v[j - 1]
            j -= 1
        k[j] = a
        v[j] = b
    return k, v


@njit(cache=True, nogil=True)
def record(status, disp, lx, ly, lcol, sparse, w, stride, known_keys, known_d):
    """The matched left edgels of a channel, written into the flat disparity map
    ``sparse`` (width ``w``), and the matches so far as prediction keys.

    Returns x, y, col, disparity of the matched edgels (in edgel order), the
    sorted keys ``y * stride + x`` and disparities of ``known_*`` and these
    together (a stable sort of their concatenation, earlier channels first),
    and the status tally (dissimilar, matched, ambiguous).
    """
    n = status.size
    tally = np.zeros(3, np.int64)
    for j in range(n):
        tally[status[j]] += 1
    m = tally[1]
    mx = np.empty(m, np.float32)
    my = np.empty(m, np.int32)
    mcol = np.empty(m, np.int32)
    md = np.empty(m, np.float32)
    keys = np.empty(m)
    k = 0
    for j in range(n):
        if status[j] == 1:
            mx[k] = lx[j]
            my[k] = ly[j]
            mcol[k] = lcol[j]
            md[k] = disp[j]
            sparse[np.int64(ly[j]) * w + lcol[j]] = disp[j]
            key = np.float64(ly[j]) * stride
            key += np.float64(lx[j])
            keys[k] = key
            k += 1
    keys, vals = _stable_sorted(keys, md)
    # Merge with the earlier channels' (sorted) matches; ties keep those first.
    na = known_keys.size
    out_k = np.empty(na + m)
    out_d = np.empty(na + m, np.float32)
    a = 0
    b = 0
    for i in range(na + m):
        if b >= m or (a < na and known_keys[a] <= keys[b]):
            out_k[i] = known_keys[a]
            out_d[i] = known_d[a]
            a += 1
        else:
            out_k[i] = keys[b]
            out_d[i] = vals[b]
            b += 1
    return mx, my, mcol, md, out_k, out_d, tally


@njit(cache=True, nogil=True)
def match_channel(lx, ly, lcol, lsides, lori, lmag, lchain, rx, ry, rsides, rori, rmag,
                  known_keys, known_d, reach, pstride, min_d, search, refine, gradient,
                  orientation, intensity, same, continuity, sparse, w):
    """One channel of matching._match_channel and match_pair on the edgels' own rows
    (no vertical tolerance): :func:`windows`, :func:`own_row_pairs`, :func:`decide`,
    :func:`record`.  ``pstride`` is match_pair's prediction stride.

    Returns what :func:`record` returns, and (predicted, pairs, resolved).
    """
    n = lx.size
    nr = rx.size
    lo, hi, predicted = windows(known_keys, known_d, ly, lx, reach, pstride, min_d, search,
                                refine)
    total = 0
    resolved = 0
    if n == 0 or nr == 0:
        disp = np.full(n, np.nan, np.float32)
        status = np.zeros(n, np.int8)
    else:
        # Right edgels are sorted by (row, x): one key orders them along the rows.
        stride = 4.0 * (w + 2.0 * np.float64(hi.max()) + 4.0)
        keys = np.empty(nr)
        for r in range(nr):
            key = np.float64(ry[r]) * stride
            key += np.float64(rx[r])
            keys[r] = key
        li, ri, d, cost, total = own_row_pairs(lx, ly, lo, hi, keys, stride, lsides, rsides,
                                               lori, rori, lmag, rmag, rx, gradient,
                                               orientation, intensity)
        if li.size == 0:
            disp = np.full(n, np.nan, np.float32)
            status = np.zeros(n, np.int8)
        else:
            disp, status, resolved = decide(li, ri, d, cost, lchain, ly, ry, nr, same,
                                            continuity)
    mx, my, mcol, md, out_k, out_d, tally = record(status, disp, lx, ly, lcol, sparse, w,
                                                   pstride, known_keys, known_d)
    return mx, my, mcol, md, out_k, out_d, tally, predicted, total, resolved


@njit(cache=True, nogil=True)
def cross_check(cx, cy, ccol, cd, fx, fy, fd, w, stride, reach, cross, sparse):
    """match_pair's last step: a coarse match (``c*``) whose finest-channel
    neighbours (``f*``, within ``reach`` px on its row and the next, keys
    ``y * stride + x``) put the surface more than ``cross`` px away leaves the
    flat map ``sparse`` (width ``w``) if the map still holds its value.
    """
    m = fx.size
    keys = np.empty(m)
    for i in range(m):
        key = np.float64(fy[i]) * stride
        key += np.float64(fx[i])
        keys[i] = key
    keys, kd = _stable_sorted(keys, fd)
    pred, near = predict(keys, kd, cy, cx, reach, stride)
    for j in range(cy.size):
        if near[j] and abs(pred[j] - cd[j]) > cross:
            at = np.int64(cy[j]) * w + ccol[j]
            if sparse[at] == cd[j]:
                sparse[at] = np.nan


def _warm_up() -> None:
    """Call every kernel once on tiny inputs, so that loading (or, on a fresh checkout,
    compiling) them happens at import and not inside the first timed match."""
    grad = np.zeros((5, 6), np.int16)
    grad[:, 3] = 40
    rows = np.ones(5, np.int32)
    found = np.empty(30, np.int32)
    n = edges_of(grad, grad * 0, 0 * rows, 100 * rows, rows, 0 * rows, 5 * rows,
                 np.empty(56, np.uint8), found, np.empty(30, np.int32), np.empty((5, 6), np.uint8))
    one = np.ones(1, np.int64)
    edgel_points(found, n, grad, grad, np.zeros((5, 6), np.float32), np.zeros((5, 6), np.int32),
                 0 * one, 6 * one, 0 * one, one, 2 * one, one, 4 * one, one, 5 * one)
    f = np.ones(2, np.float32)
    y = np.zeros(2, np.int32)
    f32 = np.float32
    li, ri, d, cost, _ = own_row_pairs(f, y, f - 1, f, np.zeros(2), 8.0, np.ones((2, 2), np.float32),
                                       np.ones((2, 2), np.float32), f, f, f, f, f - 1,
                                       f32(6), f32(10), f32(6))
    decide(li, ri, d, cost, y, y, y, 2, f32(1), True)
    predict(np.arange(3.0), f, y, f, 12.0, 8.0)
    sparse = np.zeros(4, np.float32)
    none = np.empty(0)
    got = match_channel(f, y, y, np.ones((2, 2), np.float32), f, f, y, f - 1, y,
                        np.ones((2, 2), np.float32), f, f, none, none.astype(np.float32),
                        12.0, 8.0, f32(0), f32(2), f32(1), f32(6), f32(10), f32(6), f32(1),
                        True, sparse, 2)
    windows(got[4], got[5], y, f, 12.0, 8.0, f32(0), f32(2), f32(1))
    record(np.ones(2, np.int8), f, f, y, y, sparse, 2, 8.0, got[4], got[5])
    cross_check(f, y, y, f, f, y, f, 2, 8.0, 3.0, 1.0, sparse)


_warm_up()
