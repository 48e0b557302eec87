"""Exact float64 geometry of a simple polygon W and its raster.

Conventions (SPEC §1):
- Coordinates are in the unit square [0, 1]^2; polygons are simple, without holes,
  stored as a ``(V, 2)`` float64 vertex array in counter-clockwise order, the first
  vertex *not* repeated at the end.
- Raster: ``R x R`` pixels; pixel ``(row i, column j)`` has its centre at
  ``x = (j + 0.5) / R``, ``y = (i + 0.5) / R`` -- rows follow y, columns follow x.
- A pixel is free when its centre lies inside W.
- A point ``q`` is visible from ``p`` when the closed segment ``pq`` lies in W.

The compiled kernels here (``numba.njit``) are the single implementation of each
predicate; :func:`visibility_mask_reference` is a plain numpy float64 reference that the
tests pin the fast raster kernels (``pebs.world.raster``) to.
"""

from __future__ import annotations

import numba
import numpy as np
import shapely

__all__ = [
    "polygon_vertices",
    "pixel_centres",
    "free_mask",
    "point_in_polygon",
    "line_of_sight",
    "segment_in_polygon",
    "first_wall_hit",
    "first_wall_hit_edge",
    "visibility_mask_reference",
    "reflex_vertex_mask",
    "as_vertices",
]


def polygon_vertices(polygon: shapely.Polygon) -> np.ndarray:
    """Exterior ring of ``polygon`` as a ``(V, 2)`` float64 CCW array without the closing vertex."""
    ring = shapely.geometry.polygon.orient(polygon, sign=1.0).exterior
    return np.ascontiguousarray(np.asarray(ring.coords, dtype=np.float64)[:-1])


def pixel_centres(resolution: int) -> np.ndarray:
    """Pixel centres as an ``(R, R, 2)`` array of ``(x, y)``; ``[i, j] = ((j+.5)/R, (i+.5)/R)``."""
    coords = (np.arange(resolution, dtype=np.float64) + 0.5) / resolution
    xs, ys = np.meshgrid(coords, coords, indexing="xy")  # xs varies along columns
    return np.stack([xs, ys], axis=-1)


def reflex_vertex_mask(vertices: np.ndarray) -> np.ndarray:
    """``(V,)`` bool: interior angle > 180 degrees, for CCW ``vertices`` ``(V, 2)``."""
    prev = np.roll(vertices, 1, axis=0)
    nxt = np.roll(vertices, -1, axis=0)
    a = vertices - prev
    b = nxt - vertices
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return cross < 0.0  # a right turn on a CCW ring is a reflex corner


# --------------------------------------------------------------------------------------
# Compiled predicates (float64). All take ``vertices`` as a (V, 2) CCW array.
# --------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")
def _orient(ax, ay, bx, by, cx, cy):
    """Twice the signed area of triangle abc (> 0: counter-clockwise)."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@numba.njit(cache=True)
def point_in_polygon(vertices, x, y):
    """Even-odd crossing test; points exactly on the boundary may go either way."""
    n = vertices.shape[0]
    inside = False
    j = n - 1
    for i in range(n):
        xi, yi = vertices[i, 0], vertices[i, 1]
        xj, yj = vertices[j, 0], vertices[j, 1]
        if (yi > y) != (yj > y):
            x_cross = xi + (y - yi) * (xj - xi) / (yj - yi)
            if x < x_cross:
                inside = not inside
        j = i
    return inside


@numba.njit(cache=True)
def _segments_cross_properly(ax, ay, bx, by, cx, cy, dx, dy):
    """True when segments ab and cd cross at a single point interior to both."""
    d1 = _orient(cx, cy, dx, dy, ax, ay)
    d2 = _orient(cx, cy, dx, dy, bx, by)
    d3 = _orient(ax, ay, bx, by, cx, cy)
    d4 = _orient(ax, ay, bx, by, dx, dy)
    return ((d1 > 0.0 and d2 < 0.0) or (d1 < 0.0 and d2 > 0.0)) and ((d3 > 0.0 and d4 < 0.0) or (d3 < 0.0 and d4 > 0.0))


@numba.njit(cache=True)
def segment_in_polygon(vertices, ax, ay, bx, by):
    """Closed segment ab inside the closed polygon, for a and b in W (boundary allowed).

    The segment leaves W iff it crosses an edge properly, or it runs through the
    exterior between points where it touches the boundary (vertices on ab, or its ends);
    the second case is caught by testing the midpoint of every sub-segment between
    consecutive vertices lying on ab.
    """
    n = vertices.shape[0]
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        if _segments_cross_properly(ax, ay, bx, by, vertices[i, 0], vertices[i, 1], vertices[j, 0], vertices[j, 1]):
            return False
    # Between consecutive points where ab touches the boundary (its ends and the vertices
    # lying on it) the segment is wholly inside or wholly outside; a midpoint decides. This
    # also catches a chord between two boundary points that runs outside (across a notch).
    dx = bx - ax
    dy = by - ay
    length2 = dx * dx + dy * dy
    if length2 == 0.0:
        return True
    tol = 1e-12 * np.sqrt(length2)
    n_on = 0
    for i in range(n):
        if abs(_orient(ax, ay, bx, by, vertices[i, 0], vertices[i, 1])) <= tol:
            t = ((vertices[i, 0] - ax) * dx + (vertices[i, 1] - ay) * dy) / length2
            if 0.0 < t < 1.0:
                n_on += 1
    if n_on == 0:  # the common case, without allocation
        return _in_closed_polygon(vertices, ax + 0.5 * dx, ay + 0.5 * dy)
    ts = np.empty(n_on + 2)
    ts[0] = 0.0
    ts[1] = 1.0
    k = 2
    for i in range(n):
        if abs(_orient(ax, ay, bx, by, vertices[i, 0], vertices[i, 1])) <= tol:
            t = ((vertices[i, 0] - ax) * dx + (vertices[i, 1] - ay) * dy) / length2
            if 0.0 < t < 1.0:
                ts[k] = t
                k += 1
    ts_sorted = np.sort(ts)
    for m in range(k - 1):
        tm = 0.5 * (ts_sorted[m] + ts_sorted[m + 1])
        if not _in_closed_polygon(vertices, ax + tm * dx, ay + tm * dy):
            return False
    return True


@numba.njit(cache=True)
def _in_closed_polygon(vertices, x, y):
    """Inside or within 1e-12 of the boundary (a sub-segment running along an edge)."""
    n = vertices.shape[0]
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        ex = vertices[j, 0] - vertices[i, 0]
        ey = vertices[j, 1] - vertices[i, 1]
        length2 = ex * ex + ey * ey
        t = 0.0 if length2 == 0.0 else ((x - vertices[i, 0]) * ex + (y - vertices[i, 1]) * ey) / length2
        t = min(max(t, 0.0), 1.0)
        qx = vertices[i, 0] + t * ex - x
        qy = vertices[i, 1] + t * ey - y
        if qx * qx + qy * qy <= 1e-24:
            return True
    return point_in_polygon(vertices, x, y)


@numba.njit(cache=True)
def line_of_sight(vertices, ax, ay, bx, by):
    """SPEC sight: the closed segment between two points of W lies in W (symmetric)."""
    return segment_in_polygon(vertices, ax, ay, bx, by)


@numba.njit(cache=True)
def first_wall_hit_edge(vertices, ax, ay, bx, by):
    """``(t, k)``: smallest parameter t in [0, 1] where segment a->b meets the boundary, and
    the edge k (from vertex k to k+1) it meets there; ``(2.0, -1)`` if none.

    Touching counts, so a step that would graze a wall stops there too.
    """
    n = vertices.shape[0]
    best = 2.0
    best_edge = -1
    rx = bx - ax
    ry = by - ay
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        cx, cy = vertices[i, 0], vertices[i, 1]
        sx = vertices[j, 0] - cx
        sy = vertices[j, 1] - cy
        denom = rx * sy - ry * sx
        if denom == 0.0:
            continue  # parallel: a parallel wall cannot be the first one crossed
        qx = cx - ax
        qy = cy - ay
        t = (qx * sy - qy * sx) / denom
        u = (qx * ry - qy * rx) / denom
        if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0 and t < best:
            best = t
            best_edge = i
    return best, best_edge


@numba.njit(cache=True)
def first_wall_hit(vertices, ax, ay, bx, by):
    """Smallest parameter t in [0, 1] where segment a->b meets the boundary (2.0 if none)."""
    return first_wall_hit_edge(vertices, ax, ay, bx, by)[0]


# --------------------------------------------------------------------------------------
# Rasters
# --------------------------------------------------------------------------------------


def free_mask(polygon_or_vertices, resolution: int = 128) -> np.ndarray:
    """``(R, R)`` bool: pixel centre inside W (SPEC pixel convention)."""
    vertices = as_vertices(polygon_or_vertices)
    centres = pixel_centres(resolution).reshape(-1, 2)
    inside = shapely.contains_xy(shapely.Polygon(vertices), centres[:, 0], centres[:, 1])
    return inside.reshape(resolution, resolution)


def visibility_mask_reference(polygon_or_vertices, point, resolution: int = 128) -> np.ndarray:
    """Slow float64 reference of :func:`pebs.world.raster.visibility_mask`: a segment test per
    free pixel."""
    vertices = as_vertices(polygon_or_vertices)
    free = free_mask(vertices, resolution)
    centres = pixel_centres(resolution)
    out = np.zeros_like(free)
    px, py = float(point[0]), float(point[1])
    for i, j in zip(*np.nonzero(free)):
        out[i, j] = segment_in_polygon(vertices, px, py, centres[i, j, 0], centres[i, j, 1])
    return out


def as_vertices(polygon_or_vertices) -> np.ndarray:
    """``(V, 2)`` float64 CCW vertices of a shapely polygon, or an array as given."""
    if isinstance(polygon_or_vertices, shapely.Polygon):
        return polygon_vertices(polygon_or_vertices)
    return np.ascontiguousarray(polygon_or_vertices, dtype=np.float64)
