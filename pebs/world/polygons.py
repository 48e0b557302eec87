"""Workspace polygons: seeded random generation, normalisation, and polygon files.

Conventions (SPEC §1, §4):
- A workspace W is a simple shapely ``Polygon`` without holes, counter-clockwise (CCW)
  exterior, in unit-square coordinates: its bounding box is scaled (aspect ratio kept)
  and centred so that its longer side spans ``[margin, 1 - margin]``.
- Vertex arrays are ``(V, 2)`` float64 ``(x, y)``, CCW, the first vertex not repeated
  (what :func:`pebs.world.geometry.polygon_vertices` returns).
- Raster: ``R x R`` pixels, pixel ``(row i, col j)`` centred at ``((j+.5)/R, (i+.5)/R)``;
  a pixel is free when its centre is inside W (:func:`pebs.world.geometry.free_mask`).
- A vertex is *reflex* when its interior angle exceeds 180 degrees; the complexity of
  W is its number of reflex vertices (:func:`reflex_count`).

Generator (:func:`random_polygon`), in outline:
1. Grow a random simply connected polyomino (a union of grid cells) whose outline has
   ``b <= min(r, c - 4)`` reflex corners, where ``r`` and ``c = n - r`` are the wanted
   reflex and convex counts; its outline is an orthogonal polygon with ``b`` reflex and
   ``b + 4`` convex vertices. Growth prefers cells that extend a branch, so the shapes
   are rooms joined by corridors rather than blobs.
2. Give the columns and rows random widths, jitter the vertices, maybe rotate.
3. Add the missing ``r - b`` reflex and ``c - b - 4`` convex vertices one at a time;
   each step adds exactly one vertex of the wanted kind and leaves every other vertex's
   kind unchanged: *chamfer* a corner of that kind (one vertex becomes two of the same
   kind, the turn split between them), or *notch* / *bulge* an edge (a new vertex
   pushed slightly inwards / outwards).
4. Normalise and validate (:func:`polygon_problems`); on failure draw again from the
   same random stream, so one seed always gives one polygon.
When ``c == 3`` (no orthogonal base exists), a fallback draws a ``c``-tipped star whose
sides are concave chains; it also alternates with the orthogonal route when that keeps
failing (counts near the extremes: almost all vertices convex, or almost all reflex).
Measured on this 2-core machine: n = 40 with r = 5..20 takes ~10 ms a polygon.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import shapely
import shapely.wkt
from scipy import ndimage

from pebs.io import atomic_write_text
from pebs.world.geometry import as_vertices, free_mask, polygon_vertices, reflex_vertex_mask

__all__ = [
    "InvalidPolygonError",
    "normalize_polygon",
    "reflex_count",
    "interior_angles",
    "polygon_problems",
    "random_polygon",
    "polygon_pool",
    "load_polygon",
    "save_polygon",
]

DEFAULT_MARGIN = 0.05
# Interior angles within this many degrees of 180 are refused, so that the sign of the
# corner cross product (hence the reflex count) cannot flip under float round-off or a
# small transform.
COLLINEAR_TOL_DEG = 2.0
# Sharper convex corners are refused: a thin spike holds sub-pixel slivers of free space
# that rasterise as isolated pixels.
MIN_INTERIOR_DEG = 20.0
# The generator keeps each new turn at least this large (margin over COLLINEAR_TOL_DEG).
_MIN_TURN_GEN_DEG = 4.0
# While editing, new edges keep this multiple of the corridor width from the others (a
# margin for round-off only: edits stay inside the normalised box, so the final
# renormalisation never shrinks the shape).
_EDIT_SAFETY = 1.02
_MAX_ATTEMPTS = 200
_ORTHO_FIRST = 12  # orthogonal-route attempts before the star route is tried too


class InvalidPolygonError(ValueError):
    """A polygon file that cannot be used as a workspace; the message is one sentence
    naming the file, the problem and the fix."""


# --------------------------------------------------------------------------------------
# Normalisation and measurements
# --------------------------------------------------------------------------------------


def _dedupe_ring(vertices: np.ndarray) -> np.ndarray:
    """Drop consecutive duplicates of a ``(V, 2)`` ring, the closing vertex included.

    The first vertex of each run of duplicates is kept, so the starting vertex stays.
    """
    if len(vertices) < 2:
        return vertices
    extent = float(np.max(np.ptp(vertices, axis=0)))
    tol = 1e-12 * max(extent, 1e-300)
    keep = np.ones(len(vertices), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(vertices, axis=0), axis=1) > tol
    out = vertices[keep]
    while len(out) > 1 and np.linalg.norm(out[-1] - out[0]) <= tol:  # closed ring
        out = out[:-1]
    return out


def _signed_area(vertices: np.ndarray) -> float:
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def normalize_polygon(polygon: shapely.Polygon, margin: float = DEFAULT_MARGIN) -> shapely.Polygon:
    """Scale and centre ``polygon`` into the unit square (SPEC §1).

    The longer side of the bounding box is mapped onto ``[margin, 1 - margin]`` and the
    box is centred at ``(0.5, 0.5)`` (aspect ratio kept); the exterior is made CCW and
    consecutive duplicate vertices are removed; the starting vertex is kept.
    Idempotent, exactly: an already normalised polygon comes back with the very same
    coordinates (so saving and loading a normalised polygon is lossless).

    Raises ``ValueError`` for an empty polygon, one with holes, or one of zero extent.
    """
    if not isinstance(polygon, shapely.Polygon) or polygon.is_empty:
        raise ValueError(f"normalize_polygon needs a non-empty Polygon, got {polygon!r:.80}")
    if len(polygon.interiors):
        raise ValueError("normalize_polygon: the workspace must not have holes")
    if not 0.0 <= margin < 0.5:
        raise ValueError(f"normalize_polygon: margin must lie in [0, 0.5), got {margin}")
    vertices = _dedupe_ring(np.asarray(polygon.exterior.coords, dtype=np.float64)[:, :2])
    if len(vertices) < 3:
        raise ValueError("normalize_polygon: fewer than 3 distinct vertices")
    if _signed_area(vertices) < 0.0:
        # Reverse but keep the first vertex first, as shapely's orient does, so that
        # normalising polygon_vertices(p) or p itself gives the same coordinates.
        vertices = np.roll(vertices[::-1], 1, axis=0)
    # Apply the affine map until it is the identity up to round-off (one pass, or two
    # when large offsets leave round-off above the tolerance): the result is a fixed
    # point, so a second call returns the very same coordinates instead of drifting.
    for _ in range(4):
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        extent = float(np.max(hi - lo))
        if not np.isfinite(extent) or extent <= 0.0:
            raise ValueError("normalize_polygon: the polygon has zero or non-finite extent")
        scale = (1.0 - 2.0 * margin) / extent
        centre = 0.5 * (lo + hi)
        if abs(scale - 1.0) <= 1e-12 and np.max(np.abs(centre - 0.5)) <= 1e-12:
            break
        vertices = (vertices - centre) * scale + 0.5
    return shapely.Polygon(vertices)


def reflex_count(polygon) -> int:
    """Number of reflex vertices (interior angle > 180 deg) of a Polygon or CCW ``(V, 2)``."""
    return int(np.count_nonzero(reflex_vertex_mask(as_vertices(polygon))))


def _turns(vertices: np.ndarray) -> np.ndarray:
    """``(V,)`` signed turning angle in radians at each vertex of a CCW ring (> 0: convex)."""
    a = vertices - np.roll(vertices, 1, axis=0)
    b = np.roll(vertices, -1, axis=0) - vertices
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    dot = a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]
    return np.arctan2(cross, dot)


def interior_angles(polygon) -> np.ndarray:
    """``(V,)`` interior angles in degrees, in ``(0, 360)``, of a Polygon or CCW ``(V, 2)``."""
    return 180.0 - np.degrees(_turns(as_vertices(polygon)))


def _point_segment_distance(px, py, ax, ay, bx, by):
    """Broadcast distance from points ``(px, py)`` to segments ``(ax, ay)-(bx, by)``."""
    dx, dy = bx - ax, by - ay
    t = ((px - ax) * dx + (py - ay) * dy) / np.maximum(dx * dx + dy * dy, 1e-300)
    t = np.clip(t, 0.0, 1.0)
    ex, ey = px - ax - t * dx, py - ay - t * dy
    return np.sqrt(ex * ex + ey * ey)


def _segment_distance(a0, a1, b0, b1) -> np.ndarray:
    """Broadcast distance between segments ``a0 a1`` and ``b0 b1`` (``(..., 2)``); 0 if crossing."""
    ax, ay, bx, by = a0[..., 0], a0[..., 1], a1[..., 0], a1[..., 1]
    cx, cy, dx, dy = b0[..., 0], b0[..., 1], b1[..., 0], b1[..., 1]
    # Orientation signs of each segment's ends against the other segment's line.
    d1 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    d2 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    d3 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    d4 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    crossing = (d1 * d2 < 0.0) & (d3 * d4 < 0.0)
    # Segments that do not cross are closest at an end point of one of them.
    dist = np.minimum(
        np.minimum(
            _point_segment_distance(ax, ay, cx, cy, dx, dy),
            _point_segment_distance(bx, by, cx, cy, dx, dy),
        ),
        np.minimum(
            _point_segment_distance(cx, cy, ax, ay, bx, by),
            _point_segment_distance(dx, dy, ax, ay, bx, by),
        ),
    )
    return np.where(crossing, 0.0, dist)


def _min_nonadjacent_edge_distance(vertices: np.ndarray) -> float:
    """Smallest distance between two edges that share no vertex (``inf`` for a triangle)."""
    n = len(vertices)
    if n < 4:
        return math.inf
    a0, a1 = vertices, np.roll(vertices, -1, axis=0)
    dist = _segment_distance(a0[:, None], a1[:, None], a0[None, :], a1[None, :])
    gap = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :])
    adjacent = (gap <= 1) | (gap >= n - 1)
    return float(dist[~adjacent].min())


def _one_component(mask: np.ndarray) -> bool:
    # scipy's default structuring element in 2-D is the cross: 4-connectivity.
    _, count = ndimage.label(mask)
    return count == 1


def polygon_problems(
    polygon: shapely.Polygon,
    n_vertices: int | None = None,
    n_reflex: int | None = None,
    resolution: int = 128,
    min_corridor_px: float = 3.0,
) -> list[str]:
    """What keeps ``polygon`` from being a generated workspace; ``[]`` when it passes.

    Checks: simple without holes; inside the unit square; ``n_vertices`` vertices and
    ``n_reflex`` reflex ones (when given); no interior angle within
    ``COLLINEAR_TOL_DEG`` of 180 deg nor below ``MIN_INTERIOR_DEG``; every two edges
    that share no vertex at least ``w = min_corridor_px / resolution`` apart (unit-square
    units; this also bounds every edge length from below); ``buffer(-w/2)`` one piece;
    the free raster one 4-connected component at ``resolution`` and at
    ``resolution // 2`` (so half-resolution presets can reuse the same polygons).
    """
    problems: list[str] = []
    if not isinstance(polygon, shapely.Polygon) or polygon.is_empty:
        return ["not a non-empty Polygon"]
    if len(polygon.interiors):
        problems.append("has holes")
    if not (polygon.is_valid and polygon.exterior.is_simple):
        return problems + ["not simple"]
    vertices = polygon_vertices(polygon)
    if n_vertices is not None and len(vertices) != n_vertices:
        problems.append(f"{len(vertices)} vertices, wanted {n_vertices}")
    if n_reflex is not None and reflex_count(vertices) != n_reflex:
        problems.append(f"{reflex_count(vertices)} reflex vertices, wanted {n_reflex}")
    if vertices.min() < 0.0 or vertices.max() > 1.0:
        problems.append("leaves the unit square")
    angles = interior_angles(vertices)
    if np.any(np.abs(angles - 180.0) < COLLINEAR_TOL_DEG):
        problems.append("nearly collinear vertex")
    if angles.min() < MIN_INTERIOR_DEG:
        problems.append("spike sharper than MIN_INTERIOR_DEG")
    width = min_corridor_px / resolution
    if _min_nonadjacent_edge_distance(vertices) < width:
        problems.append("corridor or wall narrower than min_corridor_px")
    core = polygon.buffer(-0.5 * width, quad_segs=2)
    if not isinstance(core, shapely.Polygon) or core.is_empty:
        problems.append("eroded interior is not one piece")
    for res in (resolution, resolution // 2):
        if res >= 8 and not _one_component(free_mask(vertices, res)):
            problems.append(f"free raster at R={res} is not one 4-connected component")
    return problems


# --------------------------------------------------------------------------------------
# Random polygons
# --------------------------------------------------------------------------------------


def _build_disk_table() -> np.ndarray:
    """``(256,)`` bool: may an empty cell join a disk-shaped polyomino and keep it a disk?

    Bit k of the index is neighbour k of the cell, in cyclic order N, NE, E, SE, S, SW,
    W, NW. The cell's boundary is the cycle edge-N, corner-NE, edge-E, ..., corner-NW;
    an edge touches the polyomino when its side neighbour is in, a corner when any of
    its three cells is. Adding the cell keeps a topological disk iff the touched part is
    one arc that contains an edge (a corner-only contact would be a pinch point, two
    arcs would close a hole).
    """
    table = np.zeros(256, dtype=bool)
    for code in range(256):
        bit = [(code >> k) & 1 == 1 for k in range(8)]
        touched = []
        for side in range(4):  # edges at bits 0, 2, 4, 6; corners in between
            e = 2 * side
            touched.append(bit[e])
            touched.append(bit[e] or bit[e + 1] or bit[(e + 2) % 8])
        runs = sum(1 for k in range(8) if touched[k] and not touched[k - 1])
        table[code] = runs == 1 and any(touched[0::2])
    return table


_DISK_TABLE = _build_disk_table()
# (dy, dx) of neighbours N, NE, E, SE, S, SW, W, NW with rows = y (up is +y).
_NEIGHBOURS = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))


def _grow_polyomino(rng: np.random.Generator, target_reflex: int, max_side: int) -> tuple[np.ndarray, int]:
    """Random simply connected polyomino with at most ``target_reflex`` reflex corners.

    Returns ``(cells, reflex)``: ``cells`` an ``(k, 2)`` int array of ``(x, y)`` cell
    indices, ``reflex`` the number of reflex corners of its outline (the outline has
    ``2 * reflex + 4`` corners). Growth adds one disk-preserving cell at a time, with
    cells that touch a single occupied cell (branch tips) weighted up, so that arms and
    rooms form; among the growth states with the largest reflex count not above the
    target, one is drawn at random.
    """
    # Grid size: a branchy polyomino gains roughly one reflex corner per two cells; up to
    # two cells more per side for variety, but not beyond `max_side` (cell width).
    need = int(math.ceil(math.sqrt(2.2 * target_reflex + 4.0)))
    side = need + int(rng.integers(0, max(1, min(3, max_side - need + 1))))
    gw = max(2, side + int(rng.integers(-1, 2)))
    gh = max(2, side + int(rng.integers(-1, 2)))
    occ = np.zeros((gh + 2, gw + 2), dtype=bool)  # one empty cell of padding all round
    corners = np.zeros((gh + 1, gw + 1), dtype=np.int8)  # occupied cells around a grid point
    branchy = float(rng.uniform(2.0, 12.0))  # weight of branch-tip cells against others
    cap = max(1, int(rng.uniform(0.45, 0.7) * gw * gh))
    start = (int(rng.integers(1, gh + 1)), int(rng.integers(1, gw + 1)))
    # code[y, x]: bit k set when neighbour k (order of _NEIGHBOURS) of cell (y, x) is
    # occupied; n4: occupied 4-neighbours. Both kept up to date incrementally.
    code = np.zeros((gh + 2, gw + 2), dtype=np.int64)
    n4 = np.zeros((gh + 2, gw + 2), dtype=np.int64)
    border = np.ones((gh + 2, gw + 2), dtype=bool)
    border[1:-1, 1:-1] = False
    history_cells = []
    history_reflex = []
    reflex_now = 0
    cell = start
    while True:
        y, x = cell
        occ[y, x] = True
        for k, (dy, dx) in enumerate(_NEIGHBOURS):
            code[y - dy, x - dx] |= 1 << k  # (y, x) is neighbour k of (y - dy, x - dx)
            if k % 2 == 0:
                n4[y - dy, x - dx] += 1
        block = corners[y - 1 : y + 1, x - 1 : x + 1]  # the cell's 4 corner points
        reflex_now += int(np.count_nonzero(block == 2)) - int(np.count_nonzero(block == 3))
        block += 1
        history_cells.append((x - 1, y - 1))
        history_reflex.append(reflex_now)
        if len(history_cells) >= cap or reflex_now >= target_reflex + 4:
            break
        candidate = ~occ & ~border & _DISK_TABLE[code]
        if not candidate.any():
            break
        weight = np.where(candidate, np.where(n4 == 1, branchy, 1.0), 0.0).ravel()
        pick = int(rng.choice(weight.size, p=weight / weight.sum()))
        cell = (pick // (gw + 2), pick % (gw + 2))
    reflex = np.asarray(history_reflex)
    best = int(reflex[reflex <= target_reflex].max())  # state 0 (one cell) has 0
    k = int(rng.choice(np.flatnonzero(reflex == best)))
    return np.asarray(history_cells[: k + 1]), best


def _outline(cells: np.ndarray) -> np.ndarray:
    """CCW ``(V, 2)`` integer-valued outline of a disk polyomino, collinear points removed."""
    boxes = shapely.box(cells[:, 0], cells[:, 1], cells[:, 0] + 1, cells[:, 1] + 1)
    union = shapely.union_all(boxes)
    ring = np.asarray(shapely.geometry.polygon.orient(union, 1.0).exterior.coords)[:-1]
    # Exact on integer coordinates: drop points that lie on a straight run.
    a = ring - np.roll(ring, 1, axis=0)
    b = np.roll(ring, -1, axis=0) - ring
    corner = (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) != 0.0
    return ring[corner]


def _orthogonal_base(rng: np.random.Generator, target_reflex: int, width: float) -> tuple[np.ndarray, int]:
    """Jittered, maybe rotated, normalised polyomino outline ``(V, 2)`` and its reflex count."""
    # Cap the grid so that an average cell spans at least ~3 corridor widths.
    max_side = int((1.0 - 2.0 * DEFAULT_MARGIN) / (3.0 * width))
    cells, reflex = _grow_polyomino(rng, target_reflex, max_side)
    grid = _outline(cells).astype(np.int64)
    gw, gh = int(grid[:, 0].max()), int(grid[:, 1].max())
    # Random column widths and row heights: rooms and corridors of different sizes.
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(0.6, 1.6, gw))])
    ys = np.concatenate([[0.0], np.cumsum(rng.uniform(0.6, 1.6, gh))])
    vertices = np.stack([xs[grid[:, 0]], ys[grid[:, 1]]], axis=1)
    cell = min(np.diff(xs).min(), np.diff(ys).min())
    if rng.random() < 0.65:
        # Vertex jitter well below half a cell: corners stay near 90 / 270 deg, same kind.
        amplitude = rng.uniform(0.03, 0.13) * cell
        vertices = vertices + rng.uniform(-amplitude, amplitude, vertices.shape)
    if rng.random() < 0.5:
        angle = rng.uniform(0.0, 2.0 * math.pi)
        rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        vertices = vertices @ rot.T
    return polygon_vertices(normalize_polygon(shapely.Polygon(vertices))), reflex


def _edits_ok(vertices: np.ndarray, new_edges: list[int], n_reflex: int, min_turn: float, width: float) -> bool:
    """Local checks after an edit: counts, turn margins, spike angle, new-edge clearance."""
    if np.count_nonzero(reflex_vertex_mask(vertices)) != n_reflex:
        return False
    turns = _turns(vertices)
    # Inside the normalised box, so renormalising can only scale up (distances grow).
    lo, hi = DEFAULT_MARGIN - 1e-12, 1.0 - DEFAULT_MARGIN + 1e-12
    if vertices.min() < lo or vertices.max() > hi:
        return False
    if np.abs(turns).min() < min_turn or np.degrees(turns.max()) > 180.0 - MIN_INTERIOR_DEG:
        return False
    n = len(vertices)
    nxt = np.roll(vertices, -1, axis=0)
    for e in new_edges:
        gap = (np.arange(n) - e) % n
        others = (gap > 1) & (gap < n - 1)  # edges sharing no vertex with edge e
        dist = _segment_distance(vertices[e], nxt[e], vertices[others], nxt[others])
        if dist.min() < width:
            return False
    return True


def _chamfer(rng, vertices, i, n_reflex, min_turn, width):
    """Replace vertex ``i`` by two points on its edges (same kind, turn split); or None."""
    n = len(vertices)
    a, v, b = vertices[i - 1], vertices[i], vertices[(i + 1) % n]
    la, lb = np.linalg.norm(a - v), np.linalg.norm(b - v)
    # Each cut, and what it leaves of its edge, at least `width` long (a shorter edge
    # brings its two neighbours closer than `width`); at most 45 % of the edge, so a
    # later chamfer at the edge's other end still has room.
    lo_a, lo_b = max(0.12, width / la), max(0.12, width / lb)
    hi_a, hi_b = min(0.45, 1.0 - width / la), min(0.45, 1.0 - width / lb)
    if lo_a > hi_a or lo_b > hi_b:
        return None
    for _ in range(3):
        p = v + rng.uniform(lo_a, hi_a) * (a - v)
        q = v + rng.uniform(lo_b, hi_b) * (b - v)
        out = np.concatenate([vertices[:i], p[None], q[None], vertices[i + 1 :]])
        if _edits_ok(out, [i], n_reflex, min_turn, width):
            return out
    return None


def _edge_insert(rng, vertices, turns, e, sign, n_reflex, min_turn, width):
    """Insert a vertex on edge ``e``, pushed out (``sign=+1``, convex) or in (reflex); or None.

    With the new vertex at ``a + t (b - a)`` moved by ``h`` off the edge, the edge's ends
    turn by ``atan(h / (t L))`` and ``atan(h / ((1 - t) L))``: less for a bulge, more for
    a notch. ``h`` is drawn within the range that keeps both ends' kinds and margins.
    """
    n = len(vertices)
    a, b = vertices[e], vertices[(e + 1) % n]
    d = b - a
    length = float(np.linalg.norm(d))
    if length < 2.3 * width:
        return None
    outward = np.array([d[1], -d[0]]) / length  # right of a CCW edge is outside
    margin = 1.5 * min_turn
    spike = math.radians(180.0 - MIN_INTERIOR_DEG) - margin
    end_slack = []  # how much each end's turn may change
    for turn in (turns[e], turns[(e + 1) % n]):
        if sign > 0:  # bulge: the ends' turns decrease
            end_slack.append(turn - margin if turn > 0.0 else math.inf)
        else:  # notch: the ends' turns increase
            end_slack.append(-turn - margin if turn < 0.0 else spike - turn)
    for _ in range(3):
        # Both halves at least `width` long (they become edges), else anywhere mid-edge.
        t_lo = max(0.3, 1.05 * width / length)
        if t_lo >= 0.5:
            return None
        t = rng.uniform(t_lo, 1.0 - t_lo)
        # Largest offset the ends allow, and a cap at a 16 deg slope on the short side.
        h_max = min(
            math.tan(min(end_slack[0], 1.4)) * t * length if end_slack[0] > 0 else -1.0,
            math.tan(min(end_slack[1], 1.4)) * (1 - t) * length if end_slack[1] > 0 else -1.0,
            math.tan(math.radians(16.0)) * min(t, 1 - t) * length,
        )
        # Smallest offset whose new vertex turns by `margin` (both slopes ~ h / (t L)).
        h_min = math.tan(0.5 * margin) * min(t, 1 - t) * length * 1.05
        if h_max < h_min:
            continue
        h = rng.uniform(h_min, h_max)
        m = a + t * d + sign * h * outward
        out = np.concatenate([vertices[: e + 1], m[None], vertices[e + 1 :]])
        if _edits_ok(out, [e, e + 1], n_reflex, min_turn, width):
            return out
    return None


def _add_vertices(rng, vertices, add_reflex, add_convex, width) -> np.ndarray | None:
    """Add exactly ``add_reflex`` reflex and ``add_convex`` convex vertices, or None."""
    min_turn = math.radians(_MIN_TURN_GEN_DEG)
    kinds = np.array([-1] * add_reflex + [1] * add_convex)
    rng.shuffle(kinds)
    p_chamfer = rng.uniform(0.3, 0.9)  # per-polygon style: rounded corners vs dented walls
    n_reflex = reflex_count(vertices)
    for sign in kinds:
        n_reflex += sign < 0
        done = None
        turns = _turns(vertices)
        # lengths[k]: edge k, from vertex k to vertex k + 1.
        lengths = np.linalg.norm(np.roll(vertices, -1, axis=0) - vertices, axis=1)
        methods = ("chamfer", "edge") if rng.random() < p_chamfer else ("edge", "chamfer")
        for method in methods:
            if method == "chamfer":
                # Sharper corners first (weights ~ |turn|), so corners round evenly; a
                # corner needs room for two turns of well over min_turn each.
                # Long edges on both sides are needed too (the cuts must be >= width).
                shorter = np.minimum(lengths, np.roll(lengths, 1))
                usable = np.sign(turns) == sign
                usable &= (np.abs(turns) >= 3.0 * min_turn) & (shorter >= 2.5 * width)
                weight = np.where(usable, np.abs(turns) * shorter, 0.0)
            else:
                # Much longer edges first: edge length is the scarce resource (every edge
                # must stay >= width), and a long edge leaves room for a visible bump.
                weight = np.where(lengths >= 2.3 * width, lengths**3, 0.0)
            pool = np.flatnonzero(weight > 0.0)
            if len(pool) == 0:
                continue
            size = min(6, len(pool))
            picks = rng.choice(pool, size=size, replace=False, p=weight[pool] / weight[pool].sum())
            for k in picks:
                if method == "chamfer":
                    done = _chamfer(rng, vertices, int(k), n_reflex, min_turn, width)
                else:
                    done = _edge_insert(rng, vertices, turns, int(k), sign, n_reflex, min_turn, width)
                if done is not None:
                    break
            if done is not None:
                break
        if done is None:
            return None
        vertices = done
    return vertices


def _orthogonal_candidate(rng, n_vertices, n_reflex, width) -> np.ndarray | None:
    """Steps 1-3 of the module docstring: a ``(n_vertices, 2)`` candidate, or None."""
    n_convex = n_vertices - n_reflex
    base, base_reflex = _orthogonal_base(rng, min(n_reflex, n_convex - 4), width)
    if _min_nonadjacent_edge_distance(base) < _EDIT_SAFETY * width:
        return None
    add_reflex = n_reflex - base_reflex
    add_convex = n_convex - (base_reflex + 4)  # an orthogonal outline has b + 4 convex corners
    return _add_vertices(rng, base, add_reflex, add_convex, _EDIT_SAFETY * width)


def _star_candidate(rng, n_vertices, n_reflex) -> np.ndarray | None:
    """Convex ``c``-gon (``c = n - r`` tips) whose sides are bent into concave arcs.

    The tips lie on a random ellipse (so they are in convex position); side ``k`` becomes
    a circular arc of ``m_k`` equal chords bulging inwards, whose ``m_k - 1`` inner
    vertices are reflex and each turn by the same ``delta``; bending a side by its span
    ``m_k delta`` sharpens each of its two tips by about half the span. This is the
    route for ``c == 3`` (an orthogonal outline needs 4 convex corners) and for counts the
    orthogonal route rarely reaches (almost all vertices convex, or almost all reflex);
    the result is star-shaped, so less interesting for pursuit-evasion.
    """
    tips = n_vertices - n_reflex
    # Near a regular c-gon when few tips carry long bent sides (a regular c-gon's tips
    # have the most slack) or when many tips leave little turn and length per tip.
    jitter = 0.2 if 4 < tips <= 24 else 0.06
    angles = 2.0 * math.pi * (np.arange(tips) + rng.uniform(-jitter, jitter, tips)) / tips
    axes = np.array([1.0, rng.uniform(0.7 if tips > 4 else 0.9, 1.0)])
    corners = np.stack([np.cos(angles), np.sin(angles)], axis=1) * axes
    turn = rng.uniform(0.0, 2.0 * math.pi)
    rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    corners = corners @ rot.T
    # Reflex vertices per side: as even as possible (it balances the tips' load), the
    # remainder on random sides.
    segments = np.full(tips, n_reflex // tips + 1)
    segments[rng.permutation(tips)[: n_reflex % tips]] += 1
    bent = np.where(segments > 1, segments, 0)  # straight sides do not sharpen their tips
    tip_angle = math.pi - _turns(corners)  # interior angles of the convex c-gon
    # Largest common arc-vertex turn that keeps every tip above MIN_INTERIOR_DEG + 5 deg.
    slack = 2.0 * (tip_angle - math.radians(MIN_INTERIOR_DEG + 5.0))
    load = bent + np.roll(bent, 1)  # tip k sits between sides k-1 and k
    per_tip = np.where(load > 0, slack / np.maximum(load, 1), np.inf)
    delta_max = min(math.radians(12.0), float(per_tip.min()))
    # Where 4 deg does not fit, down to 0.25 deg over the collinearity ban (still far
    # above round-off, so the counts stay robust).
    delta_lo = min(math.radians(_MIN_TURN_GEN_DEG), delta_max)
    if delta_max < math.radians(COLLINEAR_TOL_DEG + 0.25):
        return None
    delta = rng.uniform(delta_lo, delta_max) if n_reflex else 0.0
    points = []
    for k in range(tips):
        a, b = corners[k], corners[(k + 1) % tips]
        points.append(a)
        chords = int(segments[k])
        if chords == 1:
            continue
        span = chords * delta
        # Circular arc from a to b bulging to the left of a->b (inside), turning right:
        # its centre lies on the right of the chord.
        d = b - a
        half = 0.5 * float(np.linalg.norm(d))
        rho = half / math.sin(0.5 * span)
        right = np.array([d[1], -d[0]]) / (2.0 * half)
        centre = 0.5 * (a + b) + right * rho * math.cos(0.5 * span)
        start = math.atan2(a[1] - centre[1], a[0] - centre[0])
        phi = start - span * np.arange(1, chords) / chords  # clockwise: right turns
        points.extend(centre + rho * np.stack([np.cos(phi), np.sin(phi)], axis=1))
    vertices = np.asarray(points)
    return vertices if _signed_area(vertices) > 0.0 else None


def random_polygon(
    n_vertices: int,
    n_reflex: int,
    seed: int,
    resolution: int = 128,
    min_corridor_px: float = 3.0,
) -> shapely.Polygon:
    """Seeded random workspace with exactly ``n_vertices`` vertices, ``n_reflex`` reflex.

    The result is normalised (:func:`normalize_polygon`) and passes
    :func:`polygon_problems` for these arguments: simple, no holes, no interior angle
    within 2 deg of 180 deg, corridors and walls at least ``min_corridor_px`` pixels of an
    ``resolution``-pixel raster wide, free raster one 4-connected component. The same
    arguments always give the same polygon (``numpy.random.default_rng(seed)`` drives
    every draw, retries included).

    Raises ``ValueError`` for impossible counts (``n_reflex > n_vertices - 3``, a simple
    polygon needs 3 convex vertices) and when no valid polygon was found within the
    attempt budget (too many vertices for the corridor width at this resolution).
    """
    n_vertices, n_reflex, seed = int(n_vertices), int(n_reflex), int(seed)
    if n_vertices < 3:
        raise ValueError(f"random_polygon: n_vertices must be at least 3, got {n_vertices}")
    if not 0 <= n_reflex <= n_vertices - 3:
        raise ValueError(
            f"random_polygon: n_reflex must lie in [0, n_vertices - 3] = [0, {n_vertices - 3}] "
            f"(a simple polygon has at least 3 convex vertices), got {n_reflex}"
        )
    if resolution < 8 or not min_corridor_px > 0.0:
        raise ValueError("random_polygon: resolution must be >= 8 and min_corridor_px > 0")
    width = min_corridor_px / resolution
    rng = np.random.default_rng(seed)
    n_convex = n_vertices - n_reflex
    base = min(n_reflex, n_convex - 4)  # reflex corners of the orthogonal base
    # Near the extremes the orthogonal route rarely succeeds: with (almost) no reflex
    # corners there is too little convex turning (360 + 90 * base deg) to share among
    # many convex vertices; with (almost) no convex ones, too few reflex corners to
    # split. Measured rule of thumb; there, alternate the routes from the start.
    long_shot = n_convex > 24 + 6 * base or n_reflex - base > 6 * (base + 1)
    ortho_first = 0 if long_shot else _ORTHO_FIRST
    for attempt in range(_MAX_ATTEMPTS):
        # The orthogonal route first; if it keeps failing, alternate with the star route.
        if n_convex >= 4 and (attempt < ortho_first or attempt % 2 == 0):
            vertices = _orthogonal_candidate(rng, n_vertices, n_reflex, width)
        else:
            vertices = _star_candidate(rng, n_vertices, n_reflex)
        if vertices is None:
            continue
        polygon = normalize_polygon(shapely.Polygon(vertices))
        if not polygon_problems(polygon, n_vertices, n_reflex, resolution, min_corridor_px):
            return polygon
    raise ValueError(
        f"random_polygon: no valid polygon with {n_vertices} vertices ({n_reflex} reflex) "
        f"and {min_corridor_px} px corridors at R={resolution} in {_MAX_ATTEMPTS} attempts "
        f"(seed {seed}); use fewer vertices, narrower corridors or a higher resolution"
    )


def polygon_pool(n_vertices: int, n_reflex: int, seeds, resolution: int = 128) -> list[shapely.Polygon]:
    """``[random_polygon(n_vertices, n_reflex, s, resolution) for s in seeds]``."""
    return [random_polygon(n_vertices, n_reflex, int(s), resolution) for s in seeds]


# --------------------------------------------------------------------------------------
# Polygon files
# --------------------------------------------------------------------------------------

_WKT_KEYWORDS = (
    "POLYGON", "MULTIPOLYGON", "POINT", "MULTIPOINT", "LINESTRING", "MULTILINESTRING",
    "LINEARRING", "GEOMETRYCOLLECTION",
)  # fmt: skip
_FORMATS = "a JSON list of [x, y] pairs, a GeoJSON Polygon or a WKT POLYGON"


def _fail(path, problem: str, fix: str):
    raise InvalidPolygonError(f"polygon file '{path}': {problem}; {fix}.")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _ring_from_positions(path, positions, what: str, geojson: bool = False) -> np.ndarray:
    """``(V, 2)`` float array from a JSON list of ``[x, y]`` positions.

    GeoJSON positions may carry more numbers (altitude), which are dropped; a plain
    vertex list must hold exactly two numbers per vertex.
    """
    if not isinstance(positions, list):
        _fail(path, f"{what} is not a list of [x, y] pairs", f"write {_FORMATS}")
    for k, pos in enumerate(positions):
        ok = isinstance(pos, list) and (len(pos) >= 2 if geojson else len(pos) == 2)
        if not ok or not all(_is_number(c) for c in pos):
            problem = f"vertex {k} of {what} is not an [x, y] pair of numbers"
            _fail(path, problem, "give every vertex as two numbers")
    return np.array([pos[:2] for pos in positions], dtype=np.float64).reshape(-1, 2)


def _rings_from_geojson(path, obj) -> list[np.ndarray]:
    """Rings (exterior first) of a GeoJSON Polygon geometry, Feature or 1-FeatureCollection."""
    kind = obj.get("type")
    if kind == "FeatureCollection":
        features = obj.get("features")
        if not isinstance(features, list) or len(features) != 1:
            count = len(features) if isinstance(features, list) else "no"
            problem = f"the FeatureCollection has {count} features"
            _fail(path, problem, "give exactly one polygon feature")
        return _rings_from_geojson(path, features[0])
    if kind == "Feature":
        geometry = obj.get("geometry")
        if not isinstance(geometry, dict):
            _fail(path, "the Feature has no geometry", "give the Feature a Polygon geometry")
        return _rings_from_geojson(path, geometry)
    if kind != "Polygon":
        _fail(path, f"the geometry is a {kind}, not a Polygon", "give a single simple polygon")
    coords = obj.get("coordinates")
    if not isinstance(coords, list) or not coords:
        _fail(path, "the Polygon has no coordinates", "give its outer ring as [x, y] pairs")
    return [_ring_from_positions(path, ring, f"ring {k}", geojson=True) for k, ring in enumerate(coords)]


def _rings_from_wkt(path, text: str) -> list[np.ndarray]:
    try:
        geometry = shapely.wkt.loads(text)
    except Exception:  # shapely raises GEOSException or others, depending on version
        example = "'POLYGON ((0 0, 1 0, 0 1, 0 0))'"
        _fail(path, "the content is not valid WKT", f"write a WKT POLYGON such as {example}")
    if not isinstance(geometry, shapely.Polygon):
        problem = f"the geometry is a {geometry.geom_type}, not a Polygon"
        _fail(path, problem, "give a single simple polygon")
    if geometry.is_empty:
        return [np.zeros((0, 2))]
    rings = [geometry.exterior, *geometry.interiors]
    return [np.asarray(ring.coords, dtype=np.float64)[:, :2] for ring in rings]


def _read_rings(path, text: str) -> list[np.ndarray]:
    """Parse any supported format into rings (exterior first), before any validation."""
    head = text.lstrip().upper()
    if str(path).lower().endswith(".wkt") or head.startswith(_WKT_KEYWORDS):
        return _rings_from_wkt(path, text)
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as err:
        where = f"line {err.lineno}, column {err.colno}"
        problem = f"the content is not valid JSON ({where}: {err.msg})"
        _fail(path, problem, f"write {_FORMATS}")
    if isinstance(obj, list):
        return [_ring_from_positions(path, obj, "the vertex list")]
    if isinstance(obj, dict):
        if "vertices" in obj:
            return [_ring_from_positions(path, obj["vertices"], "'vertices'")]
        if "type" in obj:
            return _rings_from_geojson(path, obj)
    problem = "the JSON describes no polygon (no vertex list, no 'vertices' key, no GeoJSON type)"
    _fail(path, problem, f"write {_FORMATS}")


def load_polygon(path) -> shapely.Polygon:
    """Read a workspace polygon file and return it normalised (:func:`normalize_polygon`).

    Formats: a JSON list of ``[x, y]``; JSON ``{"vertices": [[x, y], ...]}``; GeoJSON
    (a Polygon geometry, a Feature, or a FeatureCollection with one Polygon feature); WKT
    (a ``.wkt`` file, or any text starting with a WKT keyword such as ``POLYGON``). The
    ring may be closed or open, in either orientation; any units.

    Raises :class:`InvalidPolygonError` (one sentence naming the file, the problem and
    the fix) for a missing or unreadable file, unparseable content, a geometry other than
    one Polygon, holes, NaN or infinite coordinates, fewer than 3 distinct vertices, zero
    area, or a self-intersecting (non-simple) boundary.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        _fail(path, "the file does not exist", "give the path of an existing polygon file")
    except UnicodeDecodeError:
        _fail(path, "the file is not UTF-8 text", f"write {_FORMATS} as UTF-8 text")
    except OSError as err:
        problem = f"the file could not be read ({err.strerror or type(err).__name__})"
        _fail(path, problem, "check the path and its permissions")
    rings = _read_rings(path, text)
    if len(rings) > 1:
        holes = len(rings) - 1
        _fail(
            path,
            f"the polygon has {holes} hole{'s' if holes > 1 else ''} (interior rings)",
            "give only the outer boundary, as the workspace must be simply connected",
        )
    ring = rings[0]
    if not np.all(np.isfinite(ring)):
        problem = "the coordinates contain NaN or infinite values"
        _fail(path, problem, "give finite numbers for every vertex")
    ring = _dedupe_ring(ring)
    distinct = len(np.unique(ring, axis=0))
    if distinct < 3:
        noun = "vertex" if distinct == 1 else "vertices"
        problem = f"the polygon has only {distinct} distinct {noun}"
        _fail(path, problem, "give at least 3 distinct vertices")
    # Collinear vertices (rank-1 point set) mean zero area; tested on the points, not on
    # the shoelace area, which is also zero for a symmetric bow-tie.
    centred = ring - ring.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] <= 1e-12 * sv[0]:
        problem = "the polygon has zero area (its vertices are collinear)"
        _fail(path, problem, "give vertices that enclose a region")
    polygon = shapely.Polygon(ring)
    if not (polygon.is_valid and polygon.exterior.is_simple):
        problem = "the polygon intersects itself"
        _fail(path, problem, "give a simple polygon whose edges do not cross")
    return normalize_polygon(polygon)


def save_polygon(polygon: shapely.Polygon, path) -> Path:
    """Write ``polygon`` as JSON ``{"vertices": [[x, y], ...]}`` (CCW, open ring), atomically.

    The text goes to a temporary file in the target directory, which then replaces
    ``path`` (:func:`pebs.io.atomic_write_text`), so readers never see a half-written file. Floats are
    written with ``repr`` precision, so ``load_polygon(save_polygon(p, path))`` gives the
    very coordinates of ``normalize_polygon(p)``. Returns ``path`` as a ``Path``; parent
    folders are created. The polygon is written as given, not normalised.
    """
    if not isinstance(polygon, shapely.Polygon) or polygon.is_empty:
        raise ValueError(f"save_polygon needs a non-empty shapely Polygon, got {polygon!r:.80}")
    if len(polygon.interiors):
        raise ValueError("save_polygon: the polygon has holes, which the file format cannot hold")
    vertices = polygon_vertices(polygon)
    # One vertex per line for readable diffs; json.dumps writes floats with repr
    # precision (exact round trip) and refuses NaN / infinity.
    rows = [json.dumps([float(x), float(y)], allow_nan=False) for x, y in vertices]
    text = '{"vertices": [\n  ' + ",\n  ".join(rows) + "\n]}\n"
    path = atomic_write_text(path, text)
    return path
