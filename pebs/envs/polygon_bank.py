"""An append-only bank of polygons with their precomputed rasters.

Every polygon a sub-env plays in gets an index into the bank. The env state and replay
buffers store only that index (``"polygon_index"``), so the image transform can render the
free-space channel at any time, also at replay-buffer sampling time, without storing it.

Arrays (P polygons, padded to ``max_vertices``; R = resolution, W = ceil(R / 64) words):
``vertices (P, Vmax, 2)`` float64 CCW, ``n_vertices (P,)``, ``beyond_y (P, Vmax, 2)``
(:func:`~pebs.world.raster.beyond_y_ranges`), ``free (P, R, W)`` uint64,
``passable (P, 4, R, W)`` uint64 (see :mod:`pebs.world.raster`), ``y_range (P, 2)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import torch

from pebs.world.geometry import polygon_vertices, reflex_vertex_mask
from pebs.world.raster import beyond_y_ranges, free_bits_kernel, n_words, passable_bits_kernel


@dataclass
class PolygonInfo:
    """What is known of one banked polygon (for logs, evaluation tables and pictures)."""

    name: str
    n_vertices: int
    n_reflex: int


class PolygonBank:
    """Polygons and their rasters at one resolution; indices stay valid forever."""

    def __init__(self, resolution: int, max_vertices: int = 128, capacity: int = 64):
        self.resolution = resolution
        self.max_vertices = max_vertices
        w = n_words(resolution)
        self.vertices = np.zeros((capacity, max_vertices, 2), dtype=np.float64)
        self.n_vertices = np.zeros(capacity, dtype=np.int64)
        self.beyond_y = np.zeros((capacity, max_vertices, 2), dtype=np.float64)
        self.free = np.zeros((capacity, resolution, w), dtype=np.uint64)
        self.passable = np.zeros((capacity, 4, resolution, w), dtype=np.uint64)
        self.y_range = np.zeros((capacity, 2), dtype=np.float64)
        self.free_pixels = np.zeros(capacity, dtype=np.int64)
        self.info: list[PolygonInfo] = []
        self.polygons: list[shapely.Polygon] = []
        self._torch_free: dict[tuple[str, int], torch.Tensor] = {}

    def __len__(self) -> int:
        return len(self.info)

    def add(self, polygon: shapely.Polygon, name: str = "") -> int:
        """Bank ``polygon`` (already normalised into the unit square); returns its index."""
        vertices = polygon_vertices(polygon)
        if len(vertices) > self.max_vertices:
            raise ValueError(
                f"polygon {name or '?'} has {len(vertices)} vertices but the bank holds at most "
                f"{self.max_vertices}; simplify it (pebs-maps does) or raise max_vertices."
            )
        index = len(self.info)
        if index == self.vertices.shape[0]:
            self._grow()
        self.vertices[index, : len(vertices)] = vertices
        self.n_vertices[index] = len(vertices)
        self.beyond_y[index, : len(vertices)] = beyond_y_ranges(vertices)
        self.free[index] = free_bits_kernel(vertices, self.resolution)
        self.passable[index] = passable_bits_kernel(vertices, self.free[index], self.resolution)
        self.y_range[index] = (vertices[:, 1].min(), vertices[:, 1].max())
        self.free_pixels[index] = int(np.bitwise_count(self.free[index]).sum(dtype=np.int64))
        self.info.append(
            PolygonInfo(name or f"polygon_{index}", len(vertices), int(reflex_vertex_mask(vertices).sum()))
        )
        self.polygons.append(polygon)
        self._torch_free.clear()
        return index

    def polygon_vertices(self, index: int) -> np.ndarray:
        """``(V, 2)`` CCW vertices of banked polygon ``index`` (a view)."""
        return self.vertices[index, : self.n_vertices[index]]

    def free_bits_torch(self, device: torch.device | str = "cpu") -> torch.Tensor:
        """``(P, R, W)`` int64 view of the free bits on ``device`` (cached until the bank grows)."""
        key = (str(device), len(self))
        if key not in self._torch_free:
            cpu = torch.from_numpy(self.free[: len(self)].view(np.int64))
            self._torch_free[key] = cpu.to(device)
        return self._torch_free[key]

    def _grow(self) -> None:
        for name in ("vertices", "n_vertices", "beyond_y", "free", "passable", "y_range", "free_pixels"):
            old = getattr(self, name)
            new = np.zeros((2 * old.shape[0],) + old.shape[1:], dtype=old.dtype)
            new[: old.shape[0]] = old
            setattr(self, name, new)
