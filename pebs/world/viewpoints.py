"""A polygon's fixed viewpoints: where a pursuer may stand to look, and what it surely sees there.

Per polygon, the reflex corners (moved ``inset_px`` pixels into W along their bisectors) and
the triangle centroids, each with the mask of free pixels a viewer there surely sees (the
env's own rule, :func:`~pebs.world.raster.hidden_bits`: free space minus the shadows and the
window halos), and the geodesic distances between them. The planner pursuer
(:mod:`pebs.baselines.planner`) scores them; the viewpoint inputs of a learned pursuer
(:class:`~pebs.envs.observations.ViewpointInputs`) describe them. Masks are bit-packed ``(R, W)`` uint64 rows in
the layout of :mod:`pebs.world.raster`; points are unit-square ``(x, y)``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numba
import numpy as np

from pebs.world.geodesic import PreparedPoints
from pebs.world.navigation import CachedPolygon, corner_points
from pebs.world.raster import hidden_bits

__all__ = [
    "Viewpoints",
    "ViewpointCache",
    "viewpoint_masks",
    "popcount",
    "region_gain",
    "region_gains",
    "moves_to",
    "moves_to_each",
    "update_explored",
]


@numba.njit(cache=True, inline="always")
def popcount(x):
    """Set bits of one uint64 word."""
    x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
    x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
    x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return (x * np.uint64(0x0101010101010101)) >> np.uint64(56)


@numba.njit(cache=True, inline="always")
def moves_to(distance, move_length):
    """Moves of length ``move_length`` a walk of ``distance`` takes to arrive: at least one
    (looking from where one stands takes a move too); the 1e-9 keeps an exact multiple exact."""
    return max(1.0, math.ceil(distance / move_length - 1e-9))


@numba.njit(cache=True)
def moves_to_each(distances, move_length):
    """:func:`moves_to` for each of ``distances`` ``(K,)`` float64."""
    out = np.empty_like(distances)
    for i in range(distances.shape[0]):
        out[i] = moves_to(distances[i], move_length)
    return out


@numba.njit(cache=True)
def region_gain(region, mask):
    """Pixels set in both ``(R, W)`` bit masks: what a viewer with view ``mask`` clears of ``region``."""
    total = 0
    for i in range(region.shape[0]):
        for w in range(region.shape[1]):
            total += popcount(region[i, w] & mask[i, w])
    return total


@numba.njit(cache=True)
def region_gains(region, masks):
    """``(K,)`` int64: :func:`region_gain` of ``region`` with each of ``masks (K, R, W)``."""
    out = np.empty(masks.shape[0], dtype=np.int64)
    for k in range(masks.shape[0]):
        out[k] = region_gain(region, masks[k])
    return out


@numba.njit(cache=True)
def viewpoint_masks(vertices, beyond_y, free, y_lo, y_hi, halo_px, points):
    """``(K, R, W)`` uint64: the free pixels a viewer at each of ``points (K, 2)`` surely
    sees, i.e. what the env clears from its region there (free space minus the shadows and
    the window halos of :func:`~pebs.world.raster.hidden_bits`)."""
    k_points = points.shape[0]
    out = np.empty((k_points,) + free.shape, dtype=np.uint64)
    hidden = np.empty_like(free)
    for k in range(k_points):
        hidden[:, :] = 0
        hidden_bits(vertices, beyond_y, points[k, 0], points[k, 1], free, y_lo, y_hi, halo_px, hidden)
        for i in range(free.shape[0]):
            for w in range(free.shape[1]):
                out[k, i, w] = free[i, w] & ~hidden[i, w]
    return out


@numba.njit(cache=True)
def update_explored(explored, region, free):
    """One update of a round's explored mask ``(R, W)`` (the pixels a player cleared in this round;
    the planner's, and :class:`~pebs.envs.observations.RoundMemory`'s), in place: add what is not contaminated; when
    no contaminated pixel is left outside it, start a new round from what is not
    contaminated now. Returns whether a new round started."""
    left = 0
    for i in range(region.shape[0]):
        for w in range(region.shape[1]):
            explored[i, w] |= free[i, w] & ~region[i, w]
            left += popcount(region[i, w] & ~explored[i, w])
    if left > 0:
        return False
    for i in range(region.shape[0]):
        for w in range(region.shape[1]):
            explored[i, w] = free[i, w] & ~region[i, w]
    return True


@dataclass
class Viewpoints:
    """A polygon's fixed viewpoints: ``points (K, 2)`` (reflex corners inset, then triangle
    centroids), ``masks (K, R, W)`` uint64 (surely seen from each) and ``distances (K, K)``
    (geodesic, unit-square units)."""

    points: np.ndarray
    masks: np.ndarray
    distances: np.ndarray
    prepared: PreparedPoints  # the points ready for any distance field (one sight test each)


class ViewpointCache:
    """The viewpoints of a bank's polygons, built on first use and kept for ``max_polygons``.

    Args:
        bank: the env's :class:`~pebs.envs.polygon_bank.PolygonBank` (its rasters and vertices).
        inset_px: how far into W the reflex-corner viewpoints sit (pixels).
        halo_px: the env's window halo (``env.window_halo_px``, pixels): what a viewer surely sees.
        max_polygons: polygons kept (least recently used dropped first).
    """

    def __init__(self, bank, inset_px: float, halo_px: float, max_polygons: int = 256):
        self.bank = bank
        self.inset_px = float(inset_px)
        self.halo_px = float(halo_px)
        self.max_polygons = int(max_polygons)
        self._kept: OrderedDict[int, Viewpoints] = OrderedDict()

    def get(self, index: int, polygon: CachedPolygon) -> Viewpoints:
        """Polygon ``index``'s viewpoints (``polygon``: its navigation cache entry)."""
        found = self._kept.get(index)
        if found is not None:
            self._kept.move_to_end(index)
            return found
        paths = polygon.paths
        corners = corner_points(paths.vertices, self.inset_px / self.bank.resolution)[paths.reflex_mask]
        points = np.ascontiguousarray(np.concatenate([corners, paths.centroids]), dtype=np.float64)
        prepared = paths.prepare_points(points)
        distances = np.stack([paths.distance_field(p)(prepared) for p in points])
        found = Viewpoints(points, self.masks(index, points), distances, prepared)
        self._kept[index] = found
        while len(self._kept) > self.max_polygons:
            self._kept.popitem(last=False)
        return found

    def masks(self, index: int, points: np.ndarray) -> np.ndarray:
        """``(K, R, W)``: what a viewer at each of ``points (K, 2)`` in polygon ``index`` surely sees."""
        bank, n = self.bank, self.bank.n_vertices[index]
        return viewpoint_masks(
            bank.vertices[index, :n],
            bank.beyond_y[index, :n],
            bank.free[index],
            bank.y_range[index, 0],
            bank.y_range[index, 1],
            self.halo_px,
            np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2),
        )
