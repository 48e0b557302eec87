"""Triangulation, dual tree and geodesics (shortest paths inside W) of one polygon.

Everything the scripted players of SPEC §5 (RLS, greedy, rash) need, precomputed once per
polygon by :class:`PolygonPaths`:

- a triangulation of W (``T = V - 2`` triangles tiling W exactly, vertices taken from the
  polygon's own vertices) and its dual graph, which is a tree;
- the visibility graph over the reflex (and flat) vertices with all-pairs shortest paths,
  from which geodesic distances and shortest paths between arbitrary points of W follow:
  a shortest path in a simple polygon is a polyline that bends only at reflex vertices.

Conventions (SPEC §1): coordinates are in unit-square units; W is simple, without holes, its
vertices a ``(V, 2)`` float64 counter-clockwise array without the closing vertex. "Inside"
means the closed polygon: paths may run along walls and graze reflex corners.

Sight between two points uses :func:`pebs.world.geometry.line_of_sight`. That predicate is
exact for endpoints strictly inside W; an endpoint *on* the boundary (a polygon vertex, or
a point on an edge) can be joined to another by a segment that leaves W straight into the
exterior and touches nothing on its way (e.g. across a notch between two of its corners).
Every sight test here therefore adds a local cone test at each boundary endpoint: the
segment must start into the interior angle of the vertex, or into the inner half-plane of
the edge, it sits on.

Query points are made robust first (see ``PolygonPaths._prepare``): points within 1e-9 of
a vertex are moved onto it; points on an edge (within 1e-12, as rounding leaves them) or
outside W are projected onto the nearest edge and pushed 1e-11 inside. The distances
returned include that displacement, and the paths start and end at the points as given,
so ``path_length(shortest_path(a, b)) == geodesic_distance(a, b)``; the error against the
exact geodesic is at most ~1e-9 for points of W.
"""

from __future__ import annotations

from collections import deque

import numba
import numpy as np
import scipy.sparse
import shapely
from scipy.sparse.csgraph import shortest_path as _csgraph_shortest_path

from pebs.world.geometry import (
    line_of_sight,
    point_in_polygon,
    polygon_vertices,
    reflex_vertex_mask,
)

__all__ = ["PolygonPaths", "DistanceField", "FieldQuery", "PreparedPoints", "point_along_path", "path_length"]

# A query point closer than this to an edge counts as lying on it (unit-square units).
_ON_BOUNDARY_EPS = 1e-12
# A query point closer than this to a vertex is moved onto it.
_VERTEX_SNAP = 1e-9
# Inward pushes tried, in turn, for points on (or outside) an edge.
_NUDGE = (1e-11, 1e-9, 1e-7)
# Relative tolerance of the cone tests (sine of the angle by which a direction may point
# outside the closed interior cone and still count as inside).
_CONE_TOL = 1e-10

# Boundary kinds of a point, as used by the compiled sight kernels.
_KIND_INTERIOR = 0
_KIND_VERTEX = 1
_KIND_EDGE = 2


# --------------------------------------------------------------------------------------
# Compiled kernels
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _cone_ok(vertices, kind, index, dx, dy):
    """Whether direction ``(dx, dy)`` leaves a boundary point into the closed interior.

    ``kind``/``index``: interior point (always true), vertex ``index`` (inside the closed
    interior angle there), or a point on edge ``index -> index + 1`` (inside the closed
    left half-plane of the edge, the interior side on a CCW ring).
    """
    if kind == _KIND_INTERIOR:
        return True
    dn = np.sqrt(dx * dx + dy * dy)
    if dn == 0.0:
        return True
    n = vertices.shape[0]
    if kind == _KIND_EDGE:
        j = index + 1 if index + 1 < n else 0
        ex = vertices[j, 0] - vertices[index, 0]
        ey = vertices[j, 1] - vertices[index, 1]
        en = np.sqrt(ex * ex + ey * ey)
        return ex * dy - ey * dx >= -_CONE_TOL * en * dn
    # Vertex: the interior angle runs counter-clockwise from the outgoing edge e1 to the
    # reversed incoming edge e2.
    i = index
    p = i - 1 if i > 0 else n - 1
    q = i + 1 if i + 1 < n else 0
    e1x = vertices[q, 0] - vertices[i, 0]
    e1y = vertices[q, 1] - vertices[i, 1]
    e2x = vertices[p, 0] - vertices[i, 0]
    e2y = vertices[p, 1] - vertices[i, 1]
    n1 = np.sqrt(e1x * e1x + e1y * e1y)
    n2 = np.sqrt(e2x * e2x + e2y * e2y)
    c1 = (e1x * dy - e1y * dx) / (n1 * dn)  # > 0: d is left of (CCW from) e1
    c2 = (dx * e2y - dy * e2x) / (n2 * dn)  # > 0: e2 is CCW from d
    # cross(-e2, e1) = cross(in-direction, out-direction): > 0 convex corner, < 0 reflex.
    corner = -(e2x * e1y - e2y * e1x) / (n1 * n2)
    if corner > _CONE_TOL:  # convex: the cone is the intersection of two half-planes
        return c1 >= -_CONE_TOL and c2 >= -_CONE_TOL
    if corner < -_CONE_TOL:  # reflex: the cone is the union of two half-planes
        return c1 >= -_CONE_TOL or c2 >= -_CONE_TOL
    # Flat (collinear neighbours) or a spike: the inner half-plane of the outgoing edge.
    return c1 >= -_CONE_TOL


@numba.njit(cache=True)
def _sees(vertices, ax, ay, akind, aindex, bx, by, bkind, bindex):
    """SPEC sight for points that may lie on the boundary (see the module docstring)."""
    if not _cone_ok(vertices, akind, aindex, bx - ax, by - ay):
        return False
    if not _cone_ok(vertices, bkind, bindex, ax - bx, ay - by):
        return False
    return line_of_sight(vertices, ax, ay, bx, by)


@numba.njit(cache=True)
def _vertex_visibility(vertices, ids):
    """``(G, G)`` bool: polygon vertex ``ids[i]`` sees vertex ``ids[j]`` (symmetric)."""
    g = ids.shape[0]
    out = np.zeros((g, g), dtype=np.bool_)
    for a in range(g):
        out[a, a] = True
        ia = ids[a]
        for b in range(a + 1, g):
            ib = ids[b]
            s = _sees(
                vertices,
                vertices[ia, 0],
                vertices[ia, 1],
                _KIND_VERTEX,
                ia,
                vertices[ib, 0],
                vertices[ib, 1],
                _KIND_VERTEX,
                ib,
            )
            out[a, b] = s
            out[b, a] = s
    return out


@numba.njit(cache=True)
def _points_see_vertices(vertices, points, kinds, indices, ids):
    """``(K, G)`` bool: query point ``k`` sees polygon vertex ``ids[g]``."""
    k_count = points.shape[0]
    g = ids.shape[0]
    out = np.zeros((k_count, g), dtype=np.bool_)
    for k in range(k_count):
        px = points[k, 0]
        py = points[k, 1]
        for m in range(g):
            iv = ids[m]
            out[k, m] = _sees(
                vertices,
                px,
                py,
                kinds[k],
                indices[k],
                vertices[iv, 0],
                vertices[iv, 1],
                _KIND_VERTEX,
                iv,
            )
    return out


@numba.njit(cache=True)
def _point_sees_points(vertices, ax, ay, akind, aindex, points, kinds, indices):
    """``(K,)`` bool: point ``a`` sees query point ``k``."""
    k_count = points.shape[0]
    out = np.zeros(k_count, dtype=np.bool_)
    for k in range(k_count):
        out[k] = _sees(
            vertices,
            ax,
            ay,
            akind,
            aindex,
            points[k, 0],
            points[k, 1],
            kinds[k],
            indices[k],
        )
    return out


@numba.njit(cache=True)
def _points_inside(vertices, points):
    """``(K,)`` bool even-odd inside test (boundary points may go either way)."""
    out = np.zeros(points.shape[0], dtype=np.bool_)
    for k in range(points.shape[0]):
        out[k] = point_in_polygon(vertices, points[k, 0], points[k, 1])
    return out


@numba.njit(cache=True)
def _ear_clip(vertices):
    """Ear-clipping triangulation of a CCW simple polygon: ``(V - 2, 3)`` vertex ids.

    Among the valid ears it clips the best-shaped one each round (O(V^3), fine for
    V <= a few hundred). A fallback for when the constrained Delaunay triangulation
    cannot be matched to the polygon's vertices.
    """
    n = vertices.shape[0]
    out = np.zeros((max(n - 2, 0), 3), dtype=np.int64)
    if n < 3:
        return out
    prv = np.empty(n, dtype=np.int64)
    nxt = np.empty(n, dtype=np.int64)
    alive = np.ones(n, dtype=np.bool_)
    for i in range(n):
        prv[i] = i - 1 if i > 0 else n - 1
        nxt[i] = i + 1 if i + 1 < n else 0
    remaining = n
    start = 0
    t = 0
    while remaining > 3:
        best = -1
        best_q = -1.0
        fallback = -1
        fallback_area = -np.inf
        i = start
        for _ in range(remaining):
            p = prv[i]
            q = nxt[i]
            ax, ay = vertices[p, 0], vertices[p, 1]
            bx, by = vertices[i, 0], vertices[i, 1]
            cx, cy = vertices[q, 0], vertices[q, 1]
            area2 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
            if area2 > fallback_area:
                fallback_area = area2
                fallback = i
            if area2 > 0.0:
                ok = True
                j = nxt[q]
                while j != p:
                    x, y = vertices[j, 0], vertices[j, 1]
                    same = (x == ax and y == ay) or (x == bx and y == by) or (x == cx and y == cy)
                    if not same:
                        o1 = (bx - ax) * (y - ay) - (by - ay) * (x - ax)
                        o2 = (cx - bx) * (y - by) - (cy - by) * (x - bx)
                        o3 = (ax - cx) * (y - cy) - (ay - cy) * (x - cx)
                        if o1 >= 0.0 and o2 >= 0.0 and o3 >= 0.0:
                            ok = False
                            break
                    j = nxt[j]
                if ok:
                    l2 = (
                        (bx - ax) ** 2
                        + (by - ay) ** 2
                        + (cx - bx) ** 2
                        + (cy - by) ** 2
                        + (ax - cx) ** 2
                        + (ay - cy) ** 2
                    )
                    quality = area2 / l2
                    if quality > best_q:
                        best_q = quality
                        best = i
            i = nxt[i]
        if best < 0:
            best = fallback  # degenerate input: clip the fattest corner anyway
        p = prv[best]
        q = nxt[best]
        out[t, 0] = p
        out[t, 1] = best
        out[t, 2] = q
        t += 1
        nxt[p] = q
        prv[q] = p
        alive[best] = False
        remaining -= 1
        start = q
    i = start
    out[t, 0] = prv[i]
    out[t, 1] = i
    out[t, 2] = nxt[i]
    return out


# --------------------------------------------------------------------------------------
# Paths
# --------------------------------------------------------------------------------------


def path_length(path: np.ndarray) -> float:
    """Length of a polyline ``(K, 2)`` in unit-square units (0 for fewer than 2 points)."""
    path = np.asarray(path, dtype=np.float64)
    if path.shape[0] < 2:
        return 0.0
    return float(np.sum(np.hypot(*(np.diff(path, axis=0).T))))


def point_along_path(path: np.ndarray, s: float) -> np.ndarray:
    """The point at arc length ``s`` (unit-square units) from the start of ``path``.

    ``path``: ``(K, 2)`` polyline, ``K >= 1``. ``s`` is clamped to ``[0, length]``.
    Returns a ``(2,)`` float64 array (a copy).
    """
    path = np.asarray(path, dtype=np.float64)
    if path.shape[0] == 1 or s <= 0.0:
        return path[0].copy()
    seg = np.hypot(*(np.diff(path, axis=0).T))
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if s >= cum[-1]:
        return path[-1].copy()
    i = int(np.searchsorted(cum, s, side="right")) - 1
    i = min(max(i, 0), seg.shape[0] - 1)
    if seg[i] == 0.0:
        return path[i].copy()
    u = (s - cum[i]) / seg[i]
    return path[i] + u * (path[i + 1] - path[i])


class PreparedPoints:
    """Query points with their sight tests to the graph vertices done once
    (:meth:`PolygonPaths.prepare_points`): a :class:`DistanceField` of any source then
    answers for them with one sight test per point (a player's fixed viewpoints)."""

    def __init__(self, paths: PolygonPaths, points):
        self.points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        self.snapped, self.kinds, self.indices, self.offset = paths._prepare(self.points)
        if paths.graph_ids.shape[0]:
            sees = _points_see_vertices(paths.vertices, self.snapped, self.kinds, self.indices, paths.graph_ids)
            d_node = np.hypot(
                self.snapped[:, None, 0] - paths.graph_points[None, :, 0],
                self.snapped[:, None, 1] - paths.graph_points[None, :, 1],
            )  # (K, G)
            self.to_nodes = np.where(sees, d_node, np.inf)  # (K, G): straight to each graph vertex
        else:
            self.to_nodes = np.zeros((self.points.shape[0], 0))


class DistanceField:
    """Geodesic distances from one source point to any points of W.

    Built by :meth:`PolygonPaths.distance_field`; holds the source's distance to every
    graph vertex so each query costs only the sight tests of the query points (only one
    each for :class:`PreparedPoints`).
    """

    def __init__(self, paths: PolygonPaths, source):
        self.paths = paths
        self.source = np.asarray(source, dtype=np.float64).reshape(2).copy()
        prepared = PreparedPoints(paths, self.source)
        self.snapped = prepared.snapped[0]
        self.kind = int(prepared.kinds[0])
        self.index = int(prepared.indices[0])
        self.offset = float(prepared.offset[0])  # |source - snapped source| (0 inside W)
        g = paths.graph_ids.shape[0]
        if g:
            to_node = prepared.to_nodes[0]  # (G,)
            total = to_node[:, None] + paths.graph_dist  # (G entry, G node)
            self.entry = np.argmin(total, axis=0)  # (G,) first graph vertex of the path
            self.via = total[self.entry, np.arange(g)]  # (G,) distance source -> node
        else:
            self.entry = np.zeros(0, dtype=np.int64)
            self.via = np.zeros(0)

    def _solve(self, points):
        """Per point: distance (snapped ends), best last graph node (-1: straight), prep."""
        p = self.paths
        prepared = points if isinstance(points, PreparedPoints) else PreparedPoints(p, points)
        snapped = prepared.snapped
        direct = _point_sees_points(
            p.vertices,
            self.snapped[0],
            self.snapped[1],
            self.kind,
            self.index,
            snapped,
            prepared.kinds,
            prepared.indices,
        )
        dist = np.where(direct, np.hypot(*(snapped - self.snapped).T), np.inf)
        last = np.full(snapped.shape[0], -1, dtype=np.int64)
        if self.via.shape[0]:
            total = prepared.to_nodes + self.via[None, :]
            j = np.argmin(total, axis=1)
            best = total[np.arange(snapped.shape[0]), j]
            better = best < dist
            dist = np.where(better, best, dist)
            last = np.where(better, j, -1)
        return dist, last, snapped, prepared.offset

    def __call__(self, points) -> np.ndarray:
        """Geodesic distances ``(K,)`` from the source to ``points`` ``(K, 2)`` (or to
        :class:`PreparedPoints`)."""
        return self.query(points).distances

    def query(self, points) -> FieldQuery:
        """The distances to ``points`` ``(K, 2)`` (or :class:`PreparedPoints`) and, on demand,
        the shortest paths to any of them, from one sight test per point."""
        return FieldQuery(self, points)

    def path_to(self, point) -> np.ndarray:
        """Shortest path ``(K, 2)`` from the source to ``point`` ``(2,)``, ends included."""
        return self.query(np.asarray(point, dtype=np.float64).reshape(1, 2)).paths([0])[0]

    def _path(self, solved, k: int, point: np.ndarray) -> np.ndarray:
        """The path to query point ``k`` of a :meth:`_solve` result, ``point`` its unsnapped end."""
        dist, last, snapped, offset = solved
        a, b = self.snapped, snapped[k]
        if not np.isfinite(dist[k]):
            middle = self.paths._channel_path(a, b)
        elif last[k] < 0:
            middle = np.stack([a, b])
        else:
            nodes = self.paths._graph_route(int(self.entry[last[k]]), int(last[k]))
            middle = np.concatenate([a[None], self.paths.graph_points[nodes], b[None]])
        parts = [middle]
        if self.offset > 0.0:
            parts.insert(0, self.source[None])
        if offset[k] > 0.0:
            parts.append(point[None])
        return _dedupe(np.concatenate(parts))


class FieldQuery:
    """A :class:`DistanceField`'s answer for one set of query points.

    ``distances`` ``(K,)`` are the geodesic distances from the field's source; :meth:`paths`
    walks the shortest paths to the points it is asked for, reusing the same sight tests.
    """

    def __init__(self, field: DistanceField, points):
        self.field = field
        if isinstance(points, PreparedPoints):
            self.points = points.points
        else:
            points = self.points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        self._solved = field._solve(points)
        dist, _, snapped, offset = self._solved
        dist = dist.copy()
        for k in np.nonzero(~np.isfinite(dist))[0]:  # float trouble only: walk the triangle channel
            dist[k] = path_length(field.paths._channel_path(field.snapped, snapped[k]))
        self.distances = dist + offset + field.offset
        self._at_source = np.all(self.points == field.source, axis=1)
        self.distances[self._at_source] = 0.0  # a == b exactly

    def paths(self, which) -> list[np.ndarray]:
        """The shortest paths ``(L, 2)``, ends included, to the query points indexed by ``which``
        (what :meth:`DistanceField.path_to` gives for each)."""
        source = self.field.source
        return [
            np.stack([source, source]) if self._at_source[k] else self.field._path(self._solved, int(k), self.points[k])
            for k in which
        ]


def _dedupe(path: np.ndarray) -> np.ndarray:
    """Drop consecutive duplicate points, keeping at least the two ends."""
    keep = np.ones(path.shape[0], dtype=bool)
    keep[1:] = np.any(path[1:] != path[:-1], axis=1)
    out = path[keep]
    if out.shape[0] < 2:
        out = np.stack([path[0], path[-1]])
    return out


# --------------------------------------------------------------------------------------
# The per-polygon precomputation
# --------------------------------------------------------------------------------------


class PolygonPaths:
    """Triangulation, dual tree and geodesic machinery of one polygon W.

    Parameters
    ----------
    vertices_or_polygon:
        a shapely ``Polygon`` or a ``(V, 2)`` float64 CCW vertex array (no closing vertex).
    triangulation:
        ``"cdt"`` (default): shapely's constrained Delaunay triangulation, matched back to
        the polygon's vertices (falls back to ear clipping if it cannot be matched);
        ``"earclip"``: ear clipping.

    Attributes (shapes; all coordinates in unit-square units)
    ---------------------------------------------------------
    vertices: ``(V, 2)`` float64, CCW.
    polygon: the shapely ``Polygon``.
    reflex_mask: ``(V,)`` bool, interior angle > 180 degrees.
    triangles: ``(T, 3, 2)`` float64, each triangle CCW; ``T = V - 2``; they tile W.
    triangle_vertex_ids: ``(T, 3)`` int64 indices into ``vertices``.
    centroids: ``(T, 2)`` float64.
    neighbours: ``list[list[int]]``, triangles sharing an edge (the dual tree).
    graph_ids: ``(G,)`` int64, vertices of the visibility graph (reflex and flat ones).
    graph_points: ``(G, 2)`` float64, their coordinates.
    graph_visible: ``(G, G)`` bool, mutual sight.
    graph_dist: ``(G, G)`` float64, all-pairs geodesic distances between graph vertices.
    graph_pred: ``(G, G)`` int, predecessor matrix (``graph_pred[i, j]``: the node before
        ``j`` on the shortest route from ``i``; -9999 where none).
    """

    def __init__(self, vertices_or_polygon, triangulation: str = "cdt"):
        if isinstance(vertices_or_polygon, shapely.Polygon):
            vertices = polygon_vertices(vertices_or_polygon)
        else:
            vertices = np.ascontiguousarray(vertices_or_polygon, dtype=np.float64)
            if vertices.ndim != 2 or vertices.shape[1] != 2:
                raise ValueError(f"expected a (V, 2) vertex array, got {vertices.shape}")
            if vertices.shape[0] >= 2 and np.all(vertices[0] == vertices[-1]):
                vertices = vertices[:-1]
            if _signed_area(vertices) < 0.0:
                vertices = np.ascontiguousarray(vertices[::-1])
        if vertices.shape[0] < 3:
            raise ValueError(f"expected at least 3 vertices, got {vertices.shape[0]}")
        self.vertices = vertices
        self.polygon = shapely.Polygon(vertices)

        # Edge data for boundary snapping / classification.
        self._edge_a = vertices
        self._edge_d = np.roll(vertices, -1, axis=0) - vertices  # (V, 2)
        self._edge_len2 = np.maximum(np.sum(self._edge_d**2, axis=1), 1e-300)

        # Triangulation and dual tree.
        ids = None
        if triangulation == "cdt":
            ids = self._cdt_ids()
        elif triangulation != "earclip":
            raise ValueError(f"unknown triangulation {triangulation!r}")
        if ids is None:
            ids = _ear_clip(vertices)
        self.triangle_vertex_ids = ids.astype(np.int64)
        self.triangles = vertices[self.triangle_vertex_ids]  # (T, 3, 2)
        self.centroids = self.triangles.mean(axis=1)
        self.neighbours = self._dual_tree()
        tri = self.triangles
        # Inward edge normals of each triangle edge k: from vertex k to vertex k+1.
        e = np.roll(tri, -1, axis=1) - tri  # (T, 3, 2)
        self._tri_edge_len = np.maximum(np.hypot(e[..., 0], e[..., 1]), 1e-300)
        self._tri_edge_dir = e

        # Visibility graph over reflex and flat vertices.
        self.reflex_mask = reflex_vertex_mask(vertices)
        prev = np.roll(vertices, 1, axis=0)
        nxt = np.roll(vertices, -1, axis=0)
        a = vertices - prev
        b = nxt - vertices
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        scale = np.hypot(*a.T) * np.hypot(*b.T)
        flat = np.abs(cross) <= _CONE_TOL * scale
        self.graph_ids = np.nonzero(self.reflex_mask | flat)[0].astype(np.int64)
        self.graph_points = np.ascontiguousarray(vertices[self.graph_ids])
        g = self.graph_ids.shape[0]
        if g:
            self.graph_visible = _vertex_visibility(vertices, self.graph_ids)
            i, j = np.nonzero(np.triu(self.graph_visible, 1))
            w = np.hypot(*(self.graph_points[i] - self.graph_points[j]).T)
            # Sparse input: a dense one would drop weights below 1e-8 as "no edge".
            graph = scipy.sparse.csr_matrix((w, (i, j)), shape=(g, g))
            dist, pred = _csgraph_shortest_path(graph, method="FW", directed=False, return_predecessors=True)
            self.graph_dist = dist
            self.graph_pred = pred
        else:
            self.graph_visible = np.zeros((0, 0), dtype=bool)
            self.graph_dist = np.zeros((0, 0))
            self.graph_pred = np.zeros((0, 0), dtype=np.int32)

    # ---------------------------------------------------------------- triangulation

    def _cdt_ids(self):
        """Constrained Delaunay triangles as ``(T, 3)`` vertex ids, or None if unmatched."""
        v = self.vertices
        n = v.shape[0]
        try:
            tris = shapely.constrained_delaunay_triangles(self.polygon)
        except Exception:  # noqa: BLE001 - any GEOS failure: use ear clipping
            return None
        geoms = list(getattr(tris, "geoms", []))
        if len(geoms) != n - 2:
            return None
        lookup = {(float(x), float(y)): i for i, (x, y) in enumerate(v)}
        if len(lookup) != n:
            return None  # repeated vertices: ids would be ambiguous
        ids = np.empty((n - 2, 3), dtype=np.int64)
        for t, geom in enumerate(geoms):
            coords = np.asarray(geom.exterior.coords)[:-1]
            if coords.shape[0] != 3:
                return None
            for k in range(3):
                i = lookup.get((float(coords[k, 0]), float(coords[k, 1])))
                if i is None:
                    return None
                ids[t, k] = i
        p = v[ids]
        area2 = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (
            p[:, 2, 0] - p[:, 0, 0]
        )
        flip = area2 < 0.0
        ids[flip] = ids[flip][:, ::-1]
        if np.any(area2 == 0.0):
            return None
        if abs(0.5 * np.abs(area2).sum() - self.polygon.area) > 1e-9 * max(self.polygon.area, 1e-12):
            return None
        return ids

    def _dual_tree(self) -> list[list[int]]:
        edge_owner: dict[tuple[int, int], int] = {}
        nbrs: list[list[int]] = [[] for _ in range(self.triangle_vertex_ids.shape[0])]
        for t, tri in enumerate(self.triangle_vertex_ids.tolist()):
            for k in range(3):
                a, b = tri[k], tri[(k + 1) % 3]
                key = (a, b) if a < b else (b, a)
                other = edge_owner.pop(key, None)
                if other is None:
                    edge_owner[key] = t
                else:
                    nbrs[t].append(other)
                    nbrs[other].append(t)
        return nbrs

    @property
    def n_triangles(self) -> int:
        return int(self.triangle_vertex_ids.shape[0])

    def leaves(self) -> list[int]:
        """Triangles of degree <= 1 in the dual tree (the single triangle when ``T == 1``)."""
        return [t for t, nb in enumerate(self.neighbours) if len(nb) <= 1]

    def root_tree(self, root: int) -> tuple[np.ndarray, list[list[int]]]:
        """Root the dual tree at triangle ``root``: ``(parent (T,) int, children lists)``.

        ``parent[root] == -1``.
        """
        t_count = self.n_triangles
        parent = np.full(t_count, -1, dtype=np.int64)
        children: list[list[int]] = [[] for _ in range(t_count)]
        seen = np.zeros(t_count, dtype=bool)
        seen[root] = True
        queue = deque([root])
        while queue:
            t = queue.popleft()
            for u in self.neighbours[t]:
                if not seen[u]:
                    seen[u] = True
                    parent[u] = t
                    children[t].append(u)
                    queue.append(u)
        return parent, children

    def subtree_leaf_counts(self, root: int) -> np.ndarray:
        """``(T,)`` int: number of leaves (childless triangles) under each triangle, rooted at ``root``."""
        parent, children = self.root_tree(root)
        order = [root]
        for t in order:
            order.extend(children[t])
        counts = np.zeros(self.n_triangles, dtype=np.int64)
        for t in reversed(order):
            counts[t] = 1 if not children[t] else sum(int(counts[c]) for c in children[t])
        return counts

    def tree_path(self, t0: int, t1: int) -> list[int]:
        """Triangle indices along the dual tree from ``t0`` to ``t1`` inclusive."""
        parent, _ = self.root_tree(t1)
        out = [int(t0)]
        while out[-1] != t1:
            out.append(int(parent[out[-1]]))
        return out

    def locate(self, points) -> np.ndarray:
        """``(K,)`` int64: index of the triangle containing each point of ``points`` ``(K, 2)``.

        Points on a shared edge may go to either triangle; points outside every triangle
        (float noise, or truly outside W) go to the nearest triangle.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        chunk = 2048  # bounds the (chunk, T, 3, 2) temporaries
        if pts.shape[0] > chunk:
            return np.concatenate([self.locate(pts[i : i + chunk]) for i in range(0, pts.shape[0], chunk)])
        tri = self.triangles
        rel = pts[:, None, None, :] - tri[None, :, :, :]  # (K, T, 3, 2)
        d = self._tri_edge_dir[None]
        # Signed distance to each edge line, positive on the inner (left) side.
        sd = (d[..., 0] * rel[..., 1] - d[..., 1] * rel[..., 0]) / self._tri_edge_len[None]
        inner = sd.min(axis=2)  # (K, T)
        best = np.argmax(inner, axis=1)
        out = best.astype(np.int64)
        outside = inner[np.arange(pts.shape[0]), best] < -_ON_BOUNDARY_EPS
        if np.any(outside):
            r = rel[outside]  # (k, T, 3, 2)
            u = np.clip(
                (r[..., 0] * d[..., 0] + r[..., 1] * d[..., 1]) / self._tri_edge_len[None] ** 2,
                0.0,
                1.0,
            )
            gap = np.hypot(r[..., 0] - u * d[..., 0], r[..., 1] - u * d[..., 1]).min(axis=2)
            out[outside] = np.argmin(gap, axis=1)
        return out

    # ---------------------------------------------------------------- geodesics

    def _prepare(self, points: np.ndarray):
        """Move query points onto robust positions and classify them for the sight tests.

        - within ``_VERTEX_SNAP`` of a vertex (after projecting points outside W onto the
          boundary): moved onto that vertex exactly (kind vertex);
        - outside W, or within ``_ON_BOUNDARY_EPS`` of an edge: projected onto the nearest
          edge and pushed ``_NUDGE`` inside along its inner normal (kind interior). A point
          left on an edge by rounding may sit 1e-18 outside it, and then every segment from
          it "crosses" that edge; the push makes line_of_sight exact again;
        - otherwise unchanged (kind interior).

        Returns ``moved (K, 2)``, ``kinds (K,)`` int64, ``indices (K,)`` int64 (the vertex
        index for kind vertex), ``offset (K,)`` float64 = ``|point - moved|`` (unit-square
        units, 0 for points well inside W).
        """
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        k_count = pts.shape[0]
        rel = pts[:, None, :] - self._edge_a[None]  # (K, V, 2)
        u = np.clip(np.einsum("kvc,vc->kv", rel, self._edge_d) / self._edge_len2, 0.0, 1.0)
        foot = self._edge_a[None] + u[..., None] * self._edge_d[None]  # (K, V, 2)
        gap = np.hypot(pts[:, None, 0] - foot[..., 0], pts[:, None, 1] - foot[..., 1])
        e = np.argmin(gap, axis=1)
        k_idx = np.arange(k_count)
        near = gap[k_idx, e]
        inside = _points_inside(self.vertices, pts)
        boundary = ~inside | (near <= _ON_BOUNDARY_EPS)
        base = np.where(boundary[:, None], foot[k_idx, e], pts)
        dv = np.hypot(
            base[:, None, 0] - self.vertices[None, :, 0], base[:, None, 1] - self.vertices[None, :, 1]
        )  # (K, V)
        iv = np.argmin(dv, axis=1)
        at_vertex = dv[k_idx, iv] <= _VERTEX_SNAP
        moved = pts.copy()
        kinds = np.zeros(k_count, dtype=np.int64)
        indices = np.zeros(k_count, dtype=np.int64)
        moved[at_vertex] = self.vertices[iv[at_vertex]]
        kinds[at_vertex] = _KIND_VERTEX
        indices[at_vertex] = iv[at_vertex]
        for k in np.nonzero(boundary & ~at_vertex)[0]:
            edge = int(e[k])
            d = self._edge_d[edge]
            normal = np.array([-d[1], d[0]]) / np.sqrt(self._edge_len2[edge])  # inner side
            for push in _NUDGE:
                q = base[k] + push * normal
                if point_in_polygon(self.vertices, q[0], q[1]):
                    moved[k] = q
                    break
            else:  # no inside point found (degenerate sliver): stay on the edge
                moved[k] = base[k]
                kinds[k] = _KIND_EDGE
                indices[k] = edge
        offset = np.hypot(*(pts - moved).T)
        return moved, kinds, indices, offset

    def _graph_route(self, i: int, j: int) -> np.ndarray:
        """Graph node indices (into ``graph_ids``) of the shortest route ``i -> j``."""
        route = [j]
        while route[-1] != i:
            route.append(int(self.graph_pred[i, route[-1]]))
            if route[-1] < 0:
                raise RuntimeError("broken predecessor chain")
        return np.asarray(route[::-1], dtype=np.int64)

    def _channel_path(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """A path inside W (not shortest): through the midpoints of the dual-tree diagonals."""
        t0, t1 = self.locate(np.stack([a, b]))
        tris = self.tree_path(int(t0), int(t1))
        pts = [a]
        for s, t in zip(tris[:-1], tris[1:]):
            shared = np.intersect1d(self.triangle_vertex_ids[s], self.triangle_vertex_ids[t])
            pts.append(self.vertices[shared].mean(axis=0))
        pts.append(b)
        return np.asarray(pts)

    def distance_field(self, source) -> DistanceField:
        """Precompute geodesics from ``source`` ``(2,)``; call the result on ``(K, 2)`` points."""
        return DistanceField(self, source)

    def prepare_points(self, points) -> PreparedPoints:
        """``points`` ``(K, 2)`` made ready for many distance fields (see :class:`PreparedPoints`)."""
        return PreparedPoints(self, points)

    def geodesic_distances(self, a, points) -> np.ndarray:
        """Geodesic distances ``(K,)`` from ``a`` ``(2,)`` to each of ``points`` ``(K, 2)``."""
        return DistanceField(self, a)(points)

    def geodesic_distance(self, a, b) -> float:
        """Length of the shortest path inside W from ``a`` ``(2,)`` to ``b`` ``(2,)``."""
        return float(DistanceField(self, a)(np.asarray(b, dtype=np.float64)[None])[0])

    def shortest_path(self, a, b) -> np.ndarray:
        """Shortest path inside W from ``a`` to ``b``: ``(K, 2)`` polyline, both ends included.

        Straight (``K == 2``) when ``a`` sees ``b``; otherwise it bends at reflex vertices.
        ``a == b`` gives ``[a, a]``. Points outside W are first joined straight to their
        nearest boundary point.
        """
        return DistanceField(self, a).path_to(b)

    def sees(self, a, points) -> np.ndarray:
        """``(K,)`` bool: ``a`` ``(2,)`` sees each of ``points`` ``(K, 2)`` (boundary-safe)."""
        src, kinds, indices, _ = self._prepare(np.asarray(a, dtype=np.float64).reshape(1, 2))
        snapped, k2, i2, _ = self._prepare(points)
        return _point_sees_points(self.vertices, src[0, 0], src[0, 1], int(kinds[0]), int(indices[0]), snapped, k2, i2)

    point_along_path = staticmethod(point_along_path)
    path_length = staticmethod(path_length)


def _signed_area(vertices: np.ndarray) -> float:
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
