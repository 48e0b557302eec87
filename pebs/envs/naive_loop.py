"""The naive per-env step loop: shapely visibility polygons, skimage rasterising, scipy dilation.

This is the *speed baseline* of ``pebs-bench`` (the obvious implementation a researcher
would write first), not a second backend of the env: its contaminated-region growth is
the one-shot disk dilation that SPEC §8 warns leaks through thin walls. Only its
visibility raster is pinned (approximately) to :func:`pebs.world.raster.visibility_mask`
by a test, so the benchmark compares like with like.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy import ndimage
from skimage.draw import disk as draw_disk
from skimage.draw import polygon as draw_polygon

from pebs.world.geometry import polygon_vertices


def visibility_polygon(polygon: shapely.Polygon, point) -> shapely.Geometry:
    """W minus the union of the shadows of the edges facing ``point`` (shapely)."""
    vertices = polygon_vertices(polygon)
    p = np.asarray(point, dtype=np.float64)
    shadows = []
    for a, b in zip(vertices, np.roll(vertices, -1, axis=0)):
        if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) <= 0.0:
            continue
        far_a = a + 4.0 * (a - p) / max(np.linalg.norm(a - p), 1e-12)
        far_b = b + 4.0 * (b - p) / max(np.linalg.norm(b - p), 1e-12)
        shadows.append(shapely.Polygon([a, b, far_b, far_a]))
    return polygon.difference(shapely.union_all(shadows)) if shadows else polygon


def rasterize(geometry: shapely.Geometry, resolution: int) -> np.ndarray:
    """``(R, R)`` bool of pixel centres inside ``geometry`` (skimage polygon fill)."""
    mask = np.zeros((resolution, resolution), dtype=bool)
    parts = getattr(geometry, "geoms", [geometry])
    for part in parts:
        if part.geom_type != "Polygon" or part.is_empty:
            continue
        coords = np.asarray(part.exterior.coords)
        rows, cols = draw_polygon(coords[:, 1] * resolution - 0.5, coords[:, 0] * resolution - 0.5, shape=mask.shape)
        mask[rows, cols] = True
    return mask


class NaiveLoop:
    """B independent games stepped one by one with shapely / skimage / scipy."""

    def __init__(self, polygons, resolution=128, step_length=0.03, capture_radius=0.04, seed=0):
        self.polygons = list(polygons)
        self.resolution = resolution
        self.step_length = step_length
        self.capture_radius = capture_radius
        self.rng = np.random.default_rng(seed)
        self.free = [rasterize(p, resolution) for p in self.polygons]
        radius = int(np.ceil(step_length * resolution))
        yy, xx = np.mgrid[-radius : radius + 1, -radius : radius + 1]
        self.structure = xx**2 + yy**2 <= radius**2
        self.positions = np.array([[self._sample(p), self._sample(p)] for p in self.polygons])
        self.contaminated = [np.ones((2, resolution, resolution), bool) & f for f in self.free]
        self.captured = np.zeros(len(self.polygons), dtype=bool)

    def _sample(self, polygon):
        minx, miny, maxx, maxy = polygon.bounds
        while True:
            q = self.rng.uniform((minx, miny), (maxx, maxy))
            if polygon.contains(shapely.Point(q)):
                return q

    def step(self, actions: np.ndarray) -> list[np.ndarray]:
        """``actions (B, 2, 2)`` in [-1, 1] -> list of B images ``(2, 3, R, R)`` uint8."""
        images = []
        r = self.resolution
        for b, polygon in enumerate(self.polygons):
            for k in range(2):
                pos = self.positions[b, k]
                target = (actions[b, k] + 1.0) / 2.0
                delta = target - pos
                dist = np.linalg.norm(delta)
                if dist > 1e-12:
                    new = pos + delta / dist * min(self.step_length, dist)
                    if polygon.contains(shapely.LineString([pos, new])):
                        self.positions[b, k] = new
            p, e = self.positions[b]
            sight = polygon.covers(shapely.LineString([p, e]))
            frames = []
            for k in range(2):
                own, opp = self.positions[b, k], self.positions[b, 1 - k]
                visible = rasterize(visibility_polygon(polygon, own), r)
                region = ndimage.binary_dilation(self.contaminated[b][k], structure=self.structure)
                region &= self.free[b] & ~visible
                if sight:
                    region[:] = False
                    rows, cols = draw_disk((opp[1] * r - 0.5, opp[0] * r - 0.5), 2, shape=(r, r))
                    region[rows, cols] = True
                self.contaminated[b][k] = region
                own_disk = np.zeros((r, r), bool)
                rows, cols = draw_disk((own[1] * r - 0.5, own[0] * r - 0.5), 2, shape=(r, r))
                own_disk[rows, cols] = True
                frames.append(np.stack([self.free[b], own_disk, region]).astype(np.uint8))
            images.append(np.stack(frames))
            self.captured[b] = sight and np.linalg.norm(p - e) <= self.capture_radius
        return images
