"""Batched game dynamics (SPEC §2-3), compiled with numba and parallel over sub-envs.

Arrays (B sub-envs, P polygons in the bank, players indexed 0 = pursuer, 1 = evader):
- ``positions``: ``(B, 2, 2)`` float64, unit-square coordinates ``[player, (x, y)]``.
- ``actions``: ``(B, 2, 2)`` float, target points in ``[-1, 1]^2`` (mapped to ``[0, 1]^2``).
- ``contaminated``: ``(B, 2, R, W)`` uint64 bit-packed regions (see :mod:`pebs.world.raster`);
  ``contaminated[b, k]`` is where player k believes its opponent may be.
- Bank arrays: ``vertices (P, Vmax, 2)``, ``n_vertices (P,)``, ``beyond_y (P, Vmax, 2)``,
  ``free (P, R, W)``, ``passable (P, 4, R, W)``, ``y_range (P, 2)``; ``polygon_index (B,)``
  selects one per env.
"""

from __future__ import annotations

import numba
import numpy as np

from pebs.envs.streaming import store_bits_as_pixels, store_fence
from pebs.world.geometry import line_of_sight, point_in_polygon
from pebs.world.motion import move_point
from pebs.world.raster import (
    clip_to_hidden,
    disk_bits,
    disk_row_span,
    disk_rows,
    grow_bits,
    hidden_bits,
    own_pixel,
    span_word,
)


@numba.njit(cache=True)
def _update_region(
    region,
    work,
    vertices,
    beyond_y,
    free,
    passable,
    y_lo,
    y_hi,
    own_x,
    own_y,
    opp_x,
    opp_y,
    sees_opponent,
    n_grow,
    reveal_radius_px,
    halo_px,
):
    """C <- disk(opponent) if seen, else grow(C) minus what the player surely sees."""
    resolution = region.shape[0]
    if sees_opponent:
        disk_bits(region, opp_x, opp_y, reveal_radius_px, free)
        return
    grow_bits(region, passable, free, n_grow, work, resolution)
    clip_to_hidden(region, vertices, beyond_y, own_x, own_y, free, y_lo, y_hi, halo_px, work)  # work is free again


@numba.njit(cache=True, parallel=True)
def step_kernel(
    bank_vertices,
    bank_n_vertices,
    bank_beyond_y,
    bank_free,
    bank_passable,
    bank_y_range,
    polygon_index,
    positions,
    actions,
    contaminated,
    step_length,
    capture_radius,
    full_visibility,
    n_grow,
    reveal_radius_px,
    halo_px,
    active,
    sight_out,
    captured_out,
):
    """Advance every sub-env with ``active[b]`` by one simultaneous step, in place.

    Writes ``positions``, ``contaminated``, ``sight_out (B,)`` (players see each other after
    the move) and ``captured_out (B,)`` (distance <= capture radius and in sight); inactive
    sub-envs are left untouched, outputs included.
    """
    n_envs = positions.shape[0]
    n_w = contaminated.shape[3]
    for b in numba.prange(n_envs):
        if not active[b]:
            continue
        p = polygon_index[b]
        vertices = bank_vertices[p, : bank_n_vertices[p]]
        for k in range(2):
            tx = (actions[b, k, 0] + 1.0) * 0.5
            ty = (actions[b, k, 1] + 1.0) * 0.5
            nx, ny = move_point(vertices, positions[b, k, 0], positions[b, k, 1], tx, ty, step_length)
            positions[b, k, 0] = nx
            positions[b, k, 1] = ny
        px, py = positions[b, 0, 0], positions[b, 0, 1]
        ex, ey = positions[b, 1, 0], positions[b, 1, 1]
        sight = line_of_sight(vertices, px, py, ex, ey)
        sight_out[b] = sight
        dist = np.sqrt((px - ex) ** 2 + (py - ey) ** 2)
        captured_out[b] = sight and dist <= capture_radius
        work = np.empty((contaminated.shape[2], n_w), dtype=np.uint64)
        for k in range(2):
            own = positions[b, k]
            opp = positions[b, 1 - k]
            _update_region(
                contaminated[b, k],
                work,
                vertices,
                bank_beyond_y[p, : bank_n_vertices[p]],
                bank_free[p],
                bank_passable[p],
                bank_y_range[p, 0],
                bank_y_range[p, 1],
                own[0],
                own[1],
                opp[0],
                opp[1],
                sight or full_visibility,
                n_grow,
                reveal_radius_px,
                halo_px,
            )


@numba.njit(cache=True, parallel=True)
def reset_kernel(
    bank_vertices,
    bank_n_vertices,
    bank_beyond_y,
    bank_free,
    bank_y_range,
    polygon_index,
    reset_mask,
    candidates,
    hidden_start,
    min_distance,
    full_visibility,
    reveal_radius_px,
    halo_px,
    positions,
    contaminated,
    sight_out,
):
    """Place both players of every sub-env with ``reset_mask[b]`` and set their regions.

    ``candidates``: ``(B, K, 2)`` uniform points in the unit square, consumed in order: the
    first inside W is the pursuer; the evader is the first later candidate inside W at
    Euclidean distance >= ``min_distance`` (so the geodesic distance is too) and, when
    ``hidden_start``, out of sight. If none qualifies, the constraints are dropped in that
    order (hidden first) so a reset always succeeds.
    """
    n_envs = positions.shape[0]
    n_cand = candidates.shape[1]
    for b in numba.prange(n_envs):
        if not reset_mask[b]:
            continue
        p = polygon_index[b]
        vertices = bank_vertices[p, : bank_n_vertices[p]]
        first = -1
        for c in range(n_cand):
            if point_in_polygon(vertices, candidates[b, c, 0], candidates[b, c, 1]):
                first = c
                break
        if first < 0:  # practically impossible for polygons filling the square
            first = 0
            candidates[b, 0, 0] = vertices[:, 0].mean()
            candidates[b, 0, 1] = vertices[:, 1].mean()
        px, py = candidates[b, first, 0], candidates[b, first, 1]
        best = -1
        for relax in range(3):
            for c in range(first + 1, n_cand):
                ex, ey = candidates[b, c, 0], candidates[b, c, 1]
                if not point_in_polygon(vertices, ex, ey):
                    continue
                if relax < 2 and (px - ex) ** 2 + (py - ey) ** 2 < min_distance**2:
                    continue
                if relax < 1 and hidden_start and line_of_sight(vertices, px, py, ex, ey):
                    continue
                best = c
                break
            if best >= 0:
                break
        if best < 0:
            ex, ey = px, py
        else:
            ex, ey = candidates[b, best, 0], candidates[b, best, 1]
        positions[b, 0, 0] = px
        positions[b, 0, 1] = py
        positions[b, 1, 0] = ex
        positions[b, 1, 1] = ey
        sight = line_of_sight(vertices, px, py, ex, ey)
        sight_out[b] = sight
        for k in range(2):
            own = positions[b, k]
            opp = positions[b, 1 - k]
            region = contaminated[b, k]
            if sight or full_visibility:
                disk_bits(region, opp[0], opp[1], reveal_radius_px, bank_free[p])
            else:
                hidden_bits(
                    vertices,
                    bank_beyond_y[p, : bank_n_vertices[p]],
                    own[0],
                    own[1],
                    bank_free[p],
                    bank_y_range[p, 0],
                    bank_y_range[p, 1],
                    halo_px,
                    region,
                )


@numba.njit(cache=True, inline="always")
def _stream_rows(bits, flat, start):
    """Write bit-packed rows ``(R, W)`` as bytes {0, 1} into one image channel starting at
    byte ``start`` of the flat image stack ``flat`` (R a multiple of 64: 64 pixels a word)."""
    resolution = bits.shape[0]
    for i in range(resolution):
        for w in range(bits.shape[1]):
            store_bits_as_pixels(flat, start + i * resolution + 64 * w, bits[i, w])


@numba.njit(cache=True, parallel=True, boundscheck=False)
def render_kernel(bank_free, polygon_index, contaminated, own_positions, self_radius_px, out):
    """Images of one player into ``out`` uint8 ``(B, 3, R, R)`` in {0, 1}: [free space, own
    disk, contaminated]. R must be a multiple of 64 and ``out`` 64-byte aligned (the caller,
    :func:`pebs.envs.transforms.render_images`, checks both). ``contaminated``:
    ``(B, R, W)`` bits; ``own_positions``: ``(B, 2)``. The own disk is
    :func:`~pebs.world.raster.disk_bits`'s disk, drawn even where it overlaps a wall pixel.

    Written with streaming 64-pixel stores (:mod:`pebs.envs.streaming`), one channel after
    the other: interleaving the three channels row by row was 1.5x slower (three write
    streams 16 KB apart). The own-disk words are zero except on the disk's few rows.
    """
    n_envs = out.shape[0]
    resolution = out.shape[2]
    n_w = resolution // 64
    channel = resolution * resolution
    flat = out.reshape(-1)
    for b in numba.prange(n_envs):
        start = 3 * b * channel
        _stream_rows(bank_free[polygon_index[b]], flat, start)
        _stream_rows(contaminated[b], flat, start + 2 * channel)
        cx, cy = own_positions[b, 0], own_positions[b, 1]
        i0, i1 = disk_rows(cy, self_radius_px, resolution)
        own_i, own_j = own_pixel(cx, cy, resolution)
        start += channel
        for i in range(resolution):
            j0, j1 = disk_row_span(i, cx, cy, self_radius_px, resolution) if i0 <= i <= i1 else (0, -1)
            for w in range(n_w):
                word = span_word(j0 - 64 * w, j1 - 64 * w)
                if i == own_i and own_j >> 6 == w:
                    word |= np.uint64(1) << np.uint64(own_j & 63)
                store_bits_as_pixels(flat, start + i * resolution + 64 * w, word)
        store_fence()


@numba.njit(cache=True)
def observation_kernel(positions, sight, full_visibility, steps, max_steps, contaminated, observations, state, regions):
    """The env's output arrays from its state, for the B sub-envs:

    - ``observations`` float32 ``(2, B, 5)``: per player [own x, y, seen, opponent x, y],
      the opponent's coordinates zero when not seen (``sight[b] or full_visibility``);
    - ``state`` float32 ``(B, 5)``: [pursuer x, y, evader x, y, steps / max_steps];
    - ``regions`` uint64 ``(2, B, R, W)``: a copy of ``contaminated (B, 2, R, W)``, player
      first (each player's regions one block, as its TensorDict entry needs).

    One compiled pass instead of ~15 small numpy operations (68-89 instead of 100 us for
    an observation TensorDict at B = 256). The float32 values are numpy's casts.
    """
    n_envs = positions.shape[0]
    words = contaminated.shape[2] * contaminated.shape[3]
    flat_contaminated = contaminated.reshape(n_envs, 2, words)
    flat_regions = regions.reshape(2, n_envs, words)
    for b in range(n_envs):
        seen = sight[b] or full_visibility
        for k in range(2):
            observations[k, b, 0] = positions[b, k, 0]
            observations[k, b, 1] = positions[b, k, 1]
            observations[k, b, 2] = 1.0 if seen else 0.0
            observations[k, b, 3] = positions[b, 1 - k, 0] if seen else 0.0
            observations[k, b, 4] = positions[b, 1 - k, 1] if seen else 0.0
            state[b, 2 * k] = positions[b, k, 0]
            state[b, 2 * k + 1] = positions[b, k, 1]
            for n in range(words):  # flat: a loop over a row's two words does not vectorise
                flat_regions[k, b, n] = flat_contaminated[b, k, n]
        state[b, 4] = steps[b] / max_steps
