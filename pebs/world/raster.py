"""Compiled raster kernels: bit-packed visibility, passable masks, geodesic growth, images.

Bit layout: an ``R x R`` mask is stored as ``(R, W)`` ``uint64`` words, ``W = ceil(R / 64)``;
column ``j`` of row ``i`` is bit ``j % 64`` of word ``j // 64``. Rows follow y and columns
follow x (SPEC §1). Bits beyond column ``R - 1`` are always zero. 2 KB a mask at R = 128.

The visibility kernel uses the shadow-interval idea (SPEC §8): every boundary edge that
faces the viewer casts a convex shadow (three open half-planes); a pixel row meets a
shadow in one open interval of x, which is OR-ed into the row's words. Only front-facing
edges matter: a segment leaving W first crosses a front-facing edge. The tests pin this
kernel to :func:`pebs.world.geometry.visibility_mask_reference`.

Growth of the contaminated region follows paths inside W: a pixel may pass to a
neighbour only when the segment between the two pixel centres lies in W ("passable"
masks, one per direction), which stops leaks through thin walls and across corners.
Square (8-neighbour) and cross (4-neighbour) steps alternate, starting with a square, to
approximate a Euclidean step length.
"""

from __future__ import annotations

import numba
import numpy as np

from pebs.world.geometry import as_vertices, free_mask, point_in_polygon, segment_in_polygon

# Forward directions (d_row, d_col) of the passable masks; the backward four are their
# negations, read from the same masks shifted by one step.
PASS_DIRECTIONS = np.array([[0, 1], [1, 0], [1, 1], [1, -1]], dtype=np.int64)  # E, N, NE, NW


def n_words(resolution: int) -> int:
    return (resolution + 63) // 64


def pack_bits(mask: np.ndarray) -> np.ndarray:
    """``(..., R, R)`` bool -> ``(..., R, W)`` uint64 (bit j%64 of word j//64 = column j)."""
    mask = np.asarray(mask, dtype=bool)
    r = mask.shape[-1]
    w = n_words(r)
    padded = np.zeros(mask.shape[:-1] + (w * 64,), dtype=bool)
    padded[..., :r] = mask
    # little-endian bit order inside each byte, bytes little-endian inside each word
    packed = np.packbits(padded, axis=-1, bitorder="little")
    return np.ascontiguousarray(packed).view(np.uint64).reshape(mask.shape[:-1] + (w,))


def unpack_bits(bits: np.ndarray, resolution: int) -> np.ndarray:
    """Inverse of :func:`pack_bits`: ``(..., R, W)`` uint64 (or int64) -> ``(..., R, R)`` bool."""
    bits = np.ascontiguousarray(bits).view(np.uint8)
    unpacked = np.unpackbits(bits, axis=-1, bitorder="little").astype(bool)
    return unpacked[..., :resolution]


# --------------------------------------------------------------------------------------
# Word helpers
# --------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")
def _fill_columns(row_words, j0, j1):
    """OR the bits of columns j0..j1 (inclusive) into one row of words."""
    w0 = j0 >> 6
    w1 = j1 >> 6
    for w in range(w0, w1 + 1):
        lo = j0 - (w << 6) if w == w0 else 0
        hi = j1 - (w << 6) if w == w1 else 63
        width = hi - lo + 1
        if width == 64:
            row_words[w] = np.uint64(0xFFFFFFFFFFFFFFFF)
        else:
            row_words[w] |= ((np.uint64(1) << np.uint64(width)) - np.uint64(1)) << np.uint64(lo)


@numba.njit(cache=True)
def _last_word_mask(resolution):
    rem = resolution - ((resolution - 1) >> 6 << 6)
    if rem == 64:
        return np.uint64(0xFFFFFFFFFFFFFFFF)
    return (np.uint64(1) << np.uint64(rem)) - np.uint64(1)


# --------------------------------------------------------------------------------------
# Free space, passable masks (once per polygon)
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def free_bits_kernel(vertices, resolution):
    """Bit-packed free mask: pixel centre inside W. ``(R, W)`` uint64."""
    n_w = (resolution + 63) // 64
    out = np.zeros((resolution, n_w), dtype=np.uint64)
    inv = 1.0 / resolution
    for i in range(resolution):
        y = (i + 0.5) * inv
        for j in range(resolution):
            if point_in_polygon(vertices, (j + 0.5) * inv, y):
                out[i, j >> 6] |= np.uint64(1) << np.uint64(j & 63)
    return out


@numba.njit(cache=True)
def passable_bits_kernel(vertices, free_bits, resolution):
    """``(4, R, W)`` uint64: bit (d, i, j) set when pixel (i, j) and its neighbour in
    direction ``PASS_DIRECTIONS[d]`` are both free and the segment between their centres
    lies in W."""
    n_w = free_bits.shape[1]
    out = np.zeros((4, resolution, n_w), dtype=np.uint64)
    inv = 1.0 / resolution
    for d in range(4):
        di = 1 if d >= 1 else 0
        dj = 1 if (d == 0 or d == 2) else (-1 if d == 3 else 0)
        for i in range(resolution):
            i2 = i + di
            if i2 >= resolution:
                continue
            for j in range(resolution):
                j2 = j + dj
                if j2 < 0 or j2 >= resolution:
                    continue
                if (free_bits[i, j >> 6] >> np.uint64(j & 63)) & np.uint64(1) == 0:
                    continue
                if (free_bits[i2, j2 >> 6] >> np.uint64(j2 & 63)) & np.uint64(1) == 0:
                    continue
                if segment_in_polygon(vertices, (j + 0.5) * inv, (i + 0.5) * inv, (j2 + 0.5) * inv, (i2 + 0.5) * inv):
                    out[d, i, j >> 6] |= np.uint64(1) << np.uint64(j & 63)
    return out


# --------------------------------------------------------------------------------------
# Visibility
# --------------------------------------------------------------------------------------


# A convex region is OR-ed into the rows as up to four linear constraints on x per row:
# kind 0: x > alpha + beta * y; kind 1: x < alpha + beta * y; kind 2: alpha + beta * y > 0
# (a condition on the row alone, for constraints that do not involve x).
_LOWER, _UPPER, _ROW_ONLY = 0, 1, 2


@numba.njit(cache=True, inline="always")
def _set_constraint(kinds, alphas, betas, c, a0, a1, b, sign):
    """Store ``sign * (a0 + a1 * y + b * x) > 0`` as constraint ``c``."""
    if b != 0.0:
        alphas[c] = -a0 / b
        betas[c] = -a1 / b
        kinds[c] = _LOWER if sign * b > 0.0 else _UPPER
    else:
        alphas[c] = sign * a0
        betas[c] = sign * a1
        kinds[c] = _ROW_ONLY


@numba.njit(cache=True, inline="always")
def _orient_constraint(kinds, alphas, betas, c, ux, uy, vx, vy, sign):
    """Constraint ``sign * orient(u, v, q) > 0`` for q = (x, y)."""
    # orient(u, v, q) = (vx-ux)(y-uy) - (vy-uy)(x-ux) = a0 + a1 y + b x
    _set_constraint(kinds, alphas, betas, c, (vy - uy) * ux - (vx - ux) * uy, vx - ux, -(vy - uy), sign)


@numba.njit(cache=True, inline="always")
def _interval_columns(lo, hi, resolution, closed):
    """First and last column (as floats, unclipped) whose pixel centre x = (j + .5) / R lies
    in the interval (lo, hi): ``closed`` counts centres on the ends as inside."""
    if closed:
        return np.ceil(lo * resolution - 0.5), np.floor(hi * resolution - 0.5)
    return np.floor(lo * resolution - 0.5) + 1.0, np.ceil(hi * resolution - 0.5) - 1.0


@numba.njit(cache=True, inline="always")
def _fill_convex(out, kinds, alphas, betas, spans, i0, i1, resolution, closed):
    """OR the pixel centres of rows i0..i1 satisfying all three constraints into ``out``.

    ``closed`` takes the interval ends as inside (halos) rather than outside (shadows).
    ``spans`` is a ``(2, R + 8)`` uint64 scratch array.

    Two words a row (R = 128, the hot path) go to :func:`_fill_convex_w2`, whose row loop
    has no branches and compiles to SIMD code; other widths use the loop below. Both make
    the same floating-point operations, so the same bits.
    """
    if out.shape[1] == 2:
        # each constraint in its kind's slot; a padding slot never binds (x > -1e30,
        # x < 1e30, 1 > 0), so the max/min over the slots is the same number
        k0, k1, k2 = kinds[0], kinds[1], kinds[2]
        a0, a1, a2 = alphas[0], alphas[1], alphas[2]
        b0, b1, b2 = betas[0], betas[1], betas[2]
        _fill_convex_w2(
            out,
            spans,
            i0,
            i1,
            resolution,
            closed,
            a0 if k0 == _LOWER else -1e30,
            b0 if k0 == _LOWER else 0.0,
            a1 if k1 == _LOWER else -1e30,
            b1 if k1 == _LOWER else 0.0,
            a2 if k2 == _LOWER else -1e30,
            b2 if k2 == _LOWER else 0.0,
            a0 if k0 == _UPPER else 1e30,
            b0 if k0 == _UPPER else 0.0,
            a1 if k1 == _UPPER else 1e30,
            b1 if k1 == _UPPER else 0.0,
            a2 if k2 == _UPPER else 1e30,
            b2 if k2 == _UPPER else 0.0,
            a0 if k0 == _ROW_ONLY else 1.0,
            b0 if k0 == _ROW_ONLY else 0.0,
            a1 if k1 == _ROW_ONLY else 1.0,
            b1 if k1 == _ROW_ONLY else 0.0,
            a2 if k2 == _ROW_ONLY else 1.0,
            b2 if k2 == _ROW_ONLY else 0.0,
        )
        return
    inv = 1.0 / resolution
    for i in range(i0, i1 + 1):
        y = (i + 0.5) * inv
        lo = -1e30
        hi = 1e30
        for c in range(3):
            v = alphas[c] + betas[c] * y
            kind = kinds[c]
            if kind == _LOWER:
                lo = max(lo, v)
            elif kind == _UPPER:
                hi = min(hi, v)
            elif v <= 0.0:
                hi = -1e30
        if hi <= lo:
            continue
        j0f, j1f = _interval_columns(lo, hi, resolution, closed)
        j0f = max(j0f, 0.0)
        j1f = min(j1f, resolution - 1.0)
        if j1f >= j0f:
            _fill_columns(out[i], int(j0f), int(j1f))


@numba.njit(cache=True, inline="always")
def span_word(j0, j1):
    """uint64 with bits max(j0, 0)..min(j1, 63) set (none when that is empty); no branches."""
    all_ones = np.uint64(0xFFFFFFFFFFFFFFFF)
    from_j0 = all_ones << np.uint64(min(max(j0, 0), 63))
    upto_j1 = all_ones >> np.uint64(63 - min(max(j1, 0), 63))
    keep = (j0 <= 63) & (j1 >= 0) & (j0 <= j1)
    return (from_j0 & upto_j1) if keep else np.uint64(0)


@numba.njit(cache=True, boundscheck=False, inline="always")
def _fill_convex_w2(
    out,
    spans,
    i0,
    i1,
    resolution,
    closed,
    la0,
    lb0,
    la1,
    lb1,
    la2,
    lb2,
    ua0,
    ub0,
    ua1,
    ub1,
    ua2,
    ub2,
    ra0,
    rb0,
    ra1,
    rb1,
    ra2,
    rb2,
):
    """:func:`_fill_convex` for ``(R, 2)`` masks, the constraints in fixed slots: x above
    ``la + lb * y``, x below ``ua + ub * y``, and ``ra + rb * y > 0`` (three of each).

    Every row's two words are computed without a branch (selects instead) and stored into
    ``spans`` (2, R + 8), so LLVM vectorises that loop (several rows per instruction; it does not
    vectorise a read-modify-write of ``out``'s interleaved words); a second loop ORs them
    in. The floating-point values are those of the general loop.
    """
    inv = 1.0 / resolution
    last = resolution - 1.0
    n_rows = i1 - i0 + 1
    # whole blocks of 8 rows (the extra rows' words are computed, never used): no scalar
    # remainder loop after the SIMD one, which cost more than the blocks (~25 rows a call)
    for t in range((n_rows + 7) & ~7):
        y = (i0 + t + 0.5) * inv
        lo = max(max(max(-1e30, la0 + lb0 * y), la1 + lb1 * y), la2 + lb2 * y)
        hi = min(min(min(1e30, ua0 + ub0 * y), ua1 + ub1 * y), ua2 + ub2 * y)
        row_ok = min(min(ra0 + rb0 * y, ra1 + rb1 * y), ra2 + rb2 * y) > 0.0
        j0f, j1f = _interval_columns(lo, hi, resolution, closed)
        # clamped into [-1, R] before the int conversion (no overflow); empty stays empty
        j0f = min(max(j0f, 0.0), last + 1.0)
        j1f = max(min(j1f, last), -1.0)
        ok = row_ok & (hi > lo)
        j0 = int(j0f) if ok else 1
        j1 = int(j1f) if ok else 0
        spans[0, t] = span_word(j0, j1)
        spans[1, t] = span_word(j0 - 64, j1 - 64)
    for t in range(n_rows):
        out[i0 + t, 0] |= spans[0, t]
        out[i0 + t, 1] |= spans[1, t]


@numba.njit(cache=True, inline="always")
def _ray_exit_y(vx, vy, dx, dy, y_lo, y_hi):
    """y where the ray v + t d (t >= 0) leaves the box [0, 1] x [y_lo, y_hi] (vy if d = 0)."""
    t_exit = 1e30
    if dx > 0.0:
        t_exit = min(t_exit, (1.0 - vx) / dx)
    elif dx < 0.0:
        t_exit = min(t_exit, -vx / dx)
    if dy > 0.0:
        t_exit = min(t_exit, (y_hi - vy) / dy)
    elif dy < 0.0:
        t_exit = min(t_exit, (y_lo - vy) / dy)
    if t_exit >= 1e29:
        return vy
    return vy + max(t_exit, 0.0) * dy


# Slack (unit-square units, ~1e-7 pixel at R = 128) around :func:`beyond_y_ranges`, for
# the rounding of its line crossings.
_BEYOND_MARGIN = 1e-9


@numba.njit(cache=True)
def beyond_y_ranges(vertices):
    """``(V, 2)`` CCW vertices -> ``(V, 2)`` float64: for each edge k (vertex k to k + 1) the
    lowest and highest y of the part of W strictly beyond the edge's line (on its right),
    widened by ``_BEYOND_MARGIN``; ``(1, 0)``, an empty range, when no part of W is there
    (an edge of the convex hull).

    Every shadow of edge k lies beyond its line, so its pixels in W lie in these rows,
    whatever the viewer. That part of W is a polygon whose corners are the vertices beyond
    the line and the points where edges cross it, so its y extent is theirs. It cuts the
    shadow fills by about a fifth at 40 vertices (the hull's ~5 edges cast nothing in W).
    """
    n = vertices.shape[0]
    out = np.empty((n, 2))
    for k in range(n):
        k2 = k + 1 if k + 1 < n else 0
        ax, ay = vertices[k, 0], vertices[k, 1]
        bx, by = vertices[k2, 0], vertices[k2, 1]
        lo = np.inf
        hi = -np.inf
        for m in range(n):
            m2 = m + 1 if m + 1 < n else 0
            ux, uy = vertices[m, 0], vertices[m, 1]
            vx, vy = vertices[m2, 0], vertices[m2, 1]
            side_u = (bx - ax) * (uy - ay) - (by - ay) * (ux - ax)  # < 0: beyond the line
            side_v = (bx - ax) * (vy - ay) - (by - ay) * (vx - ax)
            if side_u < 0.0:
                lo = min(lo, uy)
                hi = max(hi, uy)
            if (side_u < 0.0) != (side_v < 0.0):  # edge uv enters or leaves the far side
                if side_u == 0.0:
                    y = uy
                elif side_v == 0.0:
                    y = vy
                else:
                    y = uy + side_u / (side_u - side_v) * (vy - uy)
                lo = min(lo, y)
                hi = max(hi, y)
        if lo <= hi:
            out[k, 0] = lo - _BEYOND_MARGIN
            out[k, 1] = hi + _BEYOND_MARGIN
        else:
            out[k, 0] = 1.0
            out[k, 1] = 0.0
    return out


@numba.njit(cache=True)
def _or_shadows(vertices, beyond_y, px, py, out, row_lo, row_hi, resolution, y_lo, y_hi, kinds, alphas, betas, spans):
    """OR into ``out`` (R, W) the pixel centres in the shadow of any edge facing (px, py):
    all of those in W, some of those outside (callers AND the mask with the free space).

    The shadow of edge ab is the open convex region beyond ab between the rays p->a and
    p->b. ``beyond_y`` is :func:`beyond_y_ranges` of the vertices: the shadow's rows are cut
    to those of W beyond the edge, so an edge of the convex hull casts nothing. ``kinds``,
    ``alphas``, ``betas`` are scratch arrays of length >= 4, ``spans`` is (2, R + 8) uint64.
    Only rows ``row_lo..row_hi`` are written.
    """
    n = vertices.shape[0]
    for k in range(n):
        k2 = k + 1 if k + 1 < n else 0
        ax, ay = vertices[k, 0], vertices[k, 1]
        bx, by = vertices[k2, 0], vertices[k2, 1]
        # front-facing: viewer strictly on the interior (left) side of a->b
        if (bx - ax) * (py - ay) - (by - ay) * (px - ax) <= 0.0:
            continue
        # rows: the shadow lies beyond ab along the rays from p through ab, so it stays at
        # or above min(ay, by) when both rays point up (every direction between them does),
        # at or below max(ay, by) when both point down; its part in W lies within the rows
        # of W beyond ab's line. A superset of its rows is enough: a row it misses gets an
        # empty interval.
        s_lo = max(min(ay, by) if (ay >= py and by >= py) else y_lo, beyond_y[k, 0])
        s_hi = min(max(ay, by) if (ay <= py and by <= py) else y_hi, beyond_y[k, 1])
        i0 = max(int(np.floor(max(s_lo, y_lo) * resolution - 0.5)), row_lo)
        i1 = min(int(np.ceil(min(s_hi, y_hi) * resolution - 0.5)), row_hi)
        if i1 < i0:
            continue
        _orient_constraint(kinds, alphas, betas, 0, ax, ay, bx, by, -1.0)  # beyond ab
        _orient_constraint(kinds, alphas, betas, 1, px, py, ax, ay, 1.0)  # left of p->a
        _orient_constraint(kinds, alphas, betas, 2, px, py, bx, by, -1.0)  # right of p->b
        _fill_convex(out, kinds, alphas, betas, spans, i0, i1, resolution, False)


@numba.njit(cache=True)
def _or_window_halos(
    vertices, px, py, out, row_lo, row_hi, resolution, y_lo, y_hi, halo_px, kinds, alphas, betas, spans
):
    """OR into ``out`` the pixel centres within ``halo_px`` of a window seen from (px, py).

    A window is where sight past a reflex vertex a continues into W, along the ray from a
    away from the viewer. Hidden points of W can lie a fraction of a pixel beyond a window
    where no pixel centre is hidden; keeping the pixels along windows contaminated keeps the
    region conservative (the hidden opponent is then always within a pixel of it). The halo
    follows the whole ray: a hidden vertex's ray, and a ray past the wall it hits, run
    through hidden points only, so the halo never keeps more than a pixel beside hidden
    points. Only rows ``row_lo..row_hi`` are written.
    """
    n = vertices.shape[0]
    half = halo_px / resolution
    for k in range(n):
        ax, ay = vertices[k, 0], vertices[k, 1]
        km = k - 1 if k > 0 else n - 1
        kp = k + 1 if k + 1 < n else 0
        ux, uy = vertices[km, 0], vertices[km, 1]
        wx, wy = vertices[kp, 0], vertices[kp, 1]
        # reflex on a CCW ring: a right turn u -> a -> w
        if (ax - ux) * (wy - ay) - (ay - uy) * (wx - ax) >= 0.0:
            continue
        dx = ax - px
        dy = ay - py
        dist = np.sqrt(dx * dx + dy * dy)
        if dist < 1e-12:
            continue
        if (dx * (uy - py) - dy * (ux - px)) * (dx * (wy - py) - dy * (wx - px)) <= 0.0:
            continue  # the line p-a separates the two edges at a: sight stops there
        tx = dx / dist
        ty = dy / dist
        ey = _ray_exit_y(ax, ay, tx, ty, y_lo, y_hi)
        i0 = max(int(np.floor((min(ay, ey) - half) * resolution - 0.5)), row_lo)
        i1 = min(int(np.ceil((max(ay, ey) + half) * resolution - 0.5)), row_hi)
        if i1 < i0:
            continue
        # along the ray: t . (q - a) > -half
        _set_constraint(kinds, alphas, betas, 0, half - tx * ax - ty * ay, ty, tx, 1.0)
        # across: |n . (q - a)| < half with n = (-ty, tx)
        k0 = ty * ax - tx * ay
        _set_constraint(kinds, alphas, betas, 1, half - k0, -tx, ty, 1.0)
        _set_constraint(kinds, alphas, betas, 2, half + k0, tx, -ty, 1.0)
        _fill_convex(out, kinds, alphas, betas, spans, i0, i1, resolution, True)


@numba.njit(cache=True, inline="always")
def _row_range(bits):
    """First and last row of ``bits`` (R, W) holding a set bit; (0, -1) when empty."""
    lo = -1
    hi = -1
    for i in range(bits.shape[0]):
        for w in range(bits.shape[1]):
            if bits[i, w] != 0:
                if lo < 0:
                    lo = i
                hi = i
                break
    if lo < 0:
        return 0, -1
    return lo, hi


@numba.njit(cache=True)
def _or_hidden(vertices, beyond_y, px, py, row_lo, row_hi, y_lo, y_hi, halo_px, out):
    """Rows row_lo..row_hi of ``out`` (R, W) <- shadows plus window halos of the viewer
    (exact on the free pixels); the other rows are left as they are."""
    resolution = out.shape[0]
    out[row_lo : row_hi + 1, :] = 0
    kinds = np.empty(4, dtype=np.int64)
    alphas = np.empty(4)
    betas = np.empty(4)
    spans = np.empty((2, resolution + 8), dtype=np.uint64)
    _or_shadows(vertices, beyond_y, px, py, out, row_lo, row_hi, resolution, y_lo, y_hi, kinds, alphas, betas, spans)
    if halo_px > 0.0:
        _or_window_halos(
            vertices, px, py, out, row_lo, row_hi, resolution, y_lo, y_hi, halo_px, kinds, alphas, betas, spans
        )


@numba.njit(cache=True)
def hidden_bits(vertices, beyond_y, px, py, free_bits, y_lo, y_hi, halo_px, out):
    """``out`` (R, W) <- free pixels the viewer may not see: shadows plus window halos.
    ``beyond_y``: :func:`beyond_y_ranges` of the vertices."""
    _or_hidden(vertices, beyond_y, px, py, 0, free_bits.shape[0] - 1, y_lo, y_hi, halo_px, out)
    for i in range(free_bits.shape[0]):
        for w in range(out.shape[1]):
            out[i, w] &= free_bits[i, w]


@numba.njit(cache=True)
def clip_to_hidden(region, vertices, beyond_y, px, py, free_bits, y_lo, y_hi, halo_px, work):
    """``region`` (R, W) <- ``region & hidden_bits(vertices, beyond_y, px, py, free_bits, ...)``;
    ``work`` is an (R, W) scratch buffer.

    Cheaper than the whole hidden mask: the shadows and halos are drawn only on the rows
    between the region's first and last non-empty row; the others are empty anyway.
    (Skipping single rows that are empty or already hidden was tried: the extra branch per
    row cost more than the ~10 cycles of filling the row.)
    """
    row_lo, row_hi = _row_range(region)
    if row_hi < row_lo:
        return  # an empty region stays empty
    _or_hidden(vertices, beyond_y, px, py, row_lo, row_hi, y_lo, y_hi, halo_px, work)
    for i in range(row_lo, row_hi + 1):
        for w in range(region.shape[1]):
            region[i, w] &= work[i, w] & free_bits[i, w]


@numba.njit(cache=True)
def visibility_bits(vertices, px, py, free_bits):
    """Bit-packed visibility mask ``(R, W)`` of the viewer at (px, py) inside W."""
    resolution = free_bits.shape[0]
    shadow = np.zeros_like(free_bits)
    kinds = np.empty(4, dtype=np.int64)
    alphas = np.empty(4)
    betas = np.empty(4)
    _or_shadows(
        vertices,
        beyond_y_ranges(vertices),
        px,
        py,
        shadow,
        0,
        resolution - 1,
        resolution,
        vertices[:, 1].min(),
        vertices[:, 1].max(),
        kinds,
        alphas,
        betas,
        np.empty((2, resolution + 8), dtype=np.uint64),
    )
    return free_bits & ~shadow


def visibility_mask(polygon_or_vertices, point, resolution: int = 128) -> np.ndarray:
    """``(R, R)`` bool: pixel centre inside W and the segment from ``point`` to it lies in W.

    The shadow-interval kernel :func:`visibility_bits` unpacked; pinned by the tests to
    :func:`pebs.world.geometry.visibility_mask_reference`.
    """
    vertices = as_vertices(polygon_or_vertices)
    free_bits = pack_bits(free_mask(vertices, resolution))
    bits = visibility_bits(vertices, float(point[0]), float(point[1]), free_bits)
    return unpack_bits(bits, resolution)


# --------------------------------------------------------------------------------------
# Growth of the contaminated region
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def grow_bits(region, passable, free_bits, n_steps, work, resolution):
    """Grow ``region`` (R, W) in place by ``n_steps`` pixel steps along passable links.

    Steps alternate square (8-neighbour) and cross (4-neighbour), starting with a square.
    ``passable`` is ``(4, R, W)`` from :func:`passable_bits_kernel`; ``free_bits`` (R, W) is
    the free space, which holds every pixel a passable link touches (a row equal to its free
    row cannot grow); ``work`` is an ``(R, W)`` uint64 buffer. The result stays inside the
    free space.

    Two implementations of the same bit operations: :func:`_grow_bits_w2` for two words a
    row (65 <= R <= 128, the default R = 128), the hot path; :func:`_grow_bits_generic` for
    any W. A test pins them to each other on random masks.
    """
    if region.shape[1] == 2:
        _grow_bits_w2(region, passable, free_bits, n_steps, resolution)
    else:
        _grow_bits_generic(region, passable, n_steps, work, resolution)


@numba.njit(cache=True, inline="always")
def _shl1(lo, hi):
    """The 128-bit row (lo, hi) shifted one column towards +x (bit 127 drops out)."""
    return lo << np.uint64(1), (hi << np.uint64(1)) | (lo >> np.uint64(63))


@numba.njit(cache=True, inline="always")
def _shr1(lo, hi):
    """The 128-bit row (lo, hi) shifted one column towards -x (bit 0 drops out)."""
    return (lo >> np.uint64(1)) | (hi << np.uint64(63)), hi >> np.uint64(1)


@numba.njit(cache=True, boundscheck=False)
def _grow_bits_w2(region, passable, free_bits, n_steps, resolution):
    """:func:`grow_bits` for ``(R, 2)`` regions: one pass per step, rows kept in registers.

    Each new row is gathered ("pulled") from the old rows i-1, i, i+1 and written once, in
    place: the old rows i-1 and i are carried in registers, so no work buffer, no second
    pass and no copy-back (the generic kernel makes ~12 read-modify-write passes a step).
    Rows outside [first non-empty - s, last non-empty + s] after s steps are empty and stay
    so (a step grows by one row at most), so the row range is found once and widened by one
    row a step instead of rescanning the region. A row already equal to its free row is
    left as it is: growth only adds free pixels (about half of a region's rows, the inside
    of a hidden room, are full).
    """
    last_mask = _last_word_mask(resolution)
    n_rows = region.shape[0]
    lo = -1
    hi = -1
    for i in range(n_rows):
        if region[i, 0] != 0 or region[i, 1] != 0:
            if lo < 0:
                lo = i
            hi = i
    if lo < 0:
        return  # an empty region stays empty
    zero = np.uint64(0)
    p_e = passable[0]
    p_n = passable[1]
    p_ne = passable[2]
    p_nw = passable[3]
    for step in range(n_steps):
        square = step % 2 == 0
        lo = max(lo - 1, 0)
        hi = min(hi + 1, n_rows - 1)
        # old row i-1 (zero below row 0) and old row i
        a_lo = region[lo - 1, 0] if lo > 0 else zero
        a_hi = region[lo - 1, 1] if lo > 0 else zero
        c_lo = region[lo, 0]
        c_hi = region[lo, 1]
        for i in range(lo, hi + 1):
            # old row i+1 (zero above the last row); read before row i is overwritten
            d_lo = region[i + 1, 0] if i + 1 < n_rows else zero
            d_hi = region[i + 1, 1] if i + 1 < n_rows else zero
            if c_lo == free_bits[i, 0] and c_hi == free_bits[i, 1]:
                a_lo, a_hi = c_lo, c_hi
                c_lo, c_hi = d_lo, d_hi
                continue
            e_lo = p_e[i, 0]
            e_hi = p_e[i, 1]
            # stay, E (from column j-1), W (from column j+1)
            m_lo, m_hi = _shl1(c_lo & e_lo, c_hi & e_hi)
            w_lo, w_hi = _shr1(c_lo, c_hi)
            n_lo = c_lo | m_lo | (w_lo & e_lo)
            n_hi = c_hi | m_hi | (w_hi & e_hi)
            # S (from row i+1 along row i's N link) and N (from row i-1)
            n_lo |= d_lo & p_n[i, 0]
            n_hi |= d_hi & p_n[i, 1]
            if i > 0:
                n_lo |= a_lo & p_n[i - 1, 0]
                n_hi |= a_hi & p_n[i - 1, 1]
            if square:
                # SW: from (i+1, j+1) along (i, j)'s NE link; SE: from (i+1, j-1) along NW
                s_lo, s_hi = _shr1(d_lo, d_hi)
                t_lo, t_hi = _shl1(d_lo, d_hi)
                n_lo |= (s_lo & p_ne[i, 0]) | (t_lo & p_nw[i, 0])
                n_hi |= (s_hi & p_ne[i, 1]) | (t_hi & p_nw[i, 1])
                if i > 0:
                    # NE: from (i-1, j-1) along its NE link; NW: from (i-1, j+1) along NW
                    s_lo, s_hi = _shl1(a_lo & p_ne[i - 1, 0], a_hi & p_ne[i - 1, 1])
                    t_lo, t_hi = _shr1(a_lo & p_nw[i - 1, 0], a_hi & p_nw[i - 1, 1])
                    n_lo |= s_lo | t_lo
                    n_hi |= s_hi | t_hi
            region[i, 0] = n_lo
            region[i, 1] = n_hi & last_mask
            a_lo, a_hi = c_lo, c_hi
            c_lo, c_hi = d_lo, d_hi


@numba.njit(cache=True)
def _grow_bits_generic(region, passable, n_steps, work, resolution):
    """:func:`grow_bits` for any number of words a row.

    Only the rows between the first and last non-empty row (plus one) are touched; each
    direction is one flat loop over those words, plus a carry loop across words.
    """
    n_w = region.shape[1]
    last_mask = _last_word_mask(resolution)
    one = np.uint64(1)
    top = np.uint64(63)
    reg = region.reshape(-1)
    new = work.reshape(-1)
    p_e = passable[0].reshape(-1)
    p_n = passable[1].reshape(-1)
    p_ne = passable[2].reshape(-1)
    p_nw = passable[3].reshape(-1)
    for step in range(n_steps):
        lo = -1
        hi = -1
        for k in range(resolution * n_w):
            if reg[k] != 0:
                if lo < 0:
                    lo = k // n_w
                hi = k // n_w
        if lo < 0:
            return
        r0 = max(lo - 1, 0)
        r1 = min(hi + 1, resolution - 1)
        k0 = r0 * n_w  # words of rows r0..r1
        k1 = (r1 + 1) * n_w
        kv = min(k1, (resolution - 1) * n_w)  # rows with a row above: r0..min(r1, R-2)
        for k in range(k0, k1):
            new[k] = reg[k] | ((reg[k] & p_e[k]) << one) | ((reg[k] >> one) & p_e[k])  # E, W
        for k in range(k0, kv):
            new[k + n_w] |= reg[k] & p_n[k]  # N
            new[k] |= reg[k + n_w] & p_n[k]  # S
        square = step % 2 == 0
        if square:
            for k in range(k0, kv):
                new[k + n_w] |= ((reg[k] & p_ne[k]) << one) | ((reg[k] & p_nw[k]) >> one)  # NE, NW
                new[k] |= (
                    ((reg[k + n_w] >> one) & p_ne[k])  # SW
                    | ((reg[k + n_w] << one) & p_nw[k])
                )  # SE
        if n_w > 1:  # bits crossing word boundaries, towards +x (from word w-1) and -x
            for i in range(r0, r1 + 1):
                for w in range(1, n_w):
                    k = i * n_w + w
                    new[k] |= (reg[k - 1] & p_e[k - 1]) >> top  # E
                    new[k - 1] |= (reg[k] << top) & p_e[k - 1]  # W
                    if square and i < resolution - 1:
                        new[k + n_w] |= (reg[k - 1] & p_ne[k - 1]) >> top  # NE
                        new[k - 1] |= (reg[k + n_w] << top) & p_ne[k - 1]  # SW
                        new[k - 1 + n_w] |= (reg[k] & p_nw[k]) << top  # NW
                        new[k] |= (reg[k - 1 + n_w] >> top) & p_nw[k]  # SE
        if last_mask != np.uint64(0xFFFFFFFFFFFFFFFF):
            for i in range(r0, r1 + 1):
                new[i * n_w + n_w - 1] &= last_mask
        for k in range(k0, k1):
            reg[k] = new[k]


@numba.njit(cache=True, inline="always")
def disk_rows(cy, radius_px, resolution):
    """First and last pixel row that a disk of ``radius_px`` pixels about y = ``cy`` can meet
    (clipped to the raster; empty when the first exceeds the last)."""
    ci = cy * resolution - 0.5
    return (max(int(np.floor(ci - radius_px)), 0), min(int(np.ceil(ci + radius_px)), resolution - 1))


@numba.njit(cache=True, inline="always")
def disk_row_span(i, cx, cy, radius_px, resolution):
    """Columns ``j0..j1`` of row ``i`` whose pixel centres lie within ``radius_px`` pixels
    of (cx, cy); ``j1 < j0`` when none do. The own-pixel rule is the caller's."""
    di = i - (cy * resolution - 0.5)
    rem = radius_px * radius_px - di * di
    if rem < 0.0:
        return 0, -1
    half = np.sqrt(rem)
    cj = cx * resolution - 0.5
    return (max(int(np.ceil(cj - half)), 0), min(int(np.floor(cj + half)), resolution - 1))


@numba.njit(cache=True, inline="always")
def own_pixel(cx, cy, resolution):
    """(row, column) of the pixel holding the point (cx, cy), clipped to the raster."""
    return (min(max(int(cy * resolution), 0), resolution - 1), min(max(int(cx * resolution), 0), resolution - 1))


@numba.njit(cache=True)
def disk_bits(out, cx, cy, radius_px, free_bits):
    """Overwrite ``out`` (R, W) with the free pixels whose centres lie within ``radius_px``
    pixels of (cx, cy); the pixel holding (cx, cy) is always included if free."""
    resolution = out.shape[0]
    out[:, :] = 0
    i0, i1 = disk_rows(cy, radius_px, resolution)
    for i in range(i0, i1 + 1):
        j0, j1 = disk_row_span(i, cx, cy, radius_px, resolution)
        if j1 >= j0:
            _fill_columns(out[i], j0, j1)
    own_i, own_j = own_pixel(cx, cy, resolution)
    out[own_i, own_j >> 6] |= np.uint64(1) << np.uint64(own_j & 63)
    for i in range(resolution):
        for w in range(out.shape[1]):
            out[i, w] &= free_bits[i, w]
