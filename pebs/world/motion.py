"""How a player moves in W (SPEC §2): the env's holonomic step and its exact replay.

Coordinates are unit-square units; ``vertices`` is a polygon's ``(V, 2)`` float64 CCW ring.
:func:`move_point` is the step rule the env's kernels apply (:mod:`pebs.envs.dynamics`);
:func:`simulate_moves` replays it for candidate targets, so a scripted player or a controller
knows exactly where a target point takes it.
"""

from __future__ import annotations

import numba
import numpy as np

from pebs.world.geometry import first_wall_hit_edge, point_in_polygon

__all__ = ["WALL_CLEARANCE", "STAY_TOLERANCE", "move_point", "as_sent", "simulate_moves"]

# How far from a wall a blocked step stops, perpendicular to the wall, in unit-square units
# (SPEC: "just inside"). Well above float32 resolution (~6e-8 near 1), so an observed
# position of a player at a wall is still inside W.
WALL_CLEARANCE = 1e-6
# A target closer than this is "stay": float32 actions cannot name a point more exactly.
STAY_TOLERANCE = 1e-7


@numba.njit(cache=True)
def move_point(vertices, x, y, tx, ty, step_length):
    """One holonomic step from (x, y) towards target (tx, ty) of length min(v, distance).

    A step that would touch the boundary stops ``WALL_CLEARANCE`` from the wall it meets,
    measured perpendicular to that wall (on a grazing approach the player stops earlier
    along its heading). The result is always inside W: if the stop point fails the inside
    test the player stays put.
    """
    dx = tx - x
    dy = ty - y
    dist = np.sqrt(dx * dx + dy * dy)
    if dist < STAY_TOLERANCE:
        return x, y
    ux = dx / dist
    uy = dy / dist
    length = min(step_length, dist)
    nx = x + ux * length
    ny = y + uy * length
    t, edge = first_wall_hit_edge(vertices, x, y, nx, ny)
    if t <= 1.0:
        k2 = edge + 1 if edge + 1 < vertices.shape[0] else 0
        ex = vertices[k2, 0] - vertices[edge, 0]
        ey = vertices[k2, 1] - vertices[edge, 1]
        sine = abs(ux * ey - uy * ex) / max(np.sqrt(ex * ex + ey * ey), 1e-300)
        back_off = WALL_CLEARANCE / max(sine, 1e-12)
        travel = max(t * length - back_off, 0.0)
        nx = x + ux * travel
        ny = y + uy * travel
    if not point_in_polygon(vertices, nx, ny):
        return x, y
    return nx, ny


@numba.njit(cache=True)
def _simulate_moves(vertices, x, y, targets, step_length):
    out = np.empty_like(targets)
    for k in range(targets.shape[0]):
        nx, ny = move_point(vertices, x, y, targets[k, 0], targets[k, 1], step_length)
        out[k, 0] = nx
        out[k, 1] = ny
    return out


def as_sent(targets: np.ndarray) -> np.ndarray:
    """Target points ``(..., 2)`` as the env receives them: clipped to the unit square and
    rounded through the float32 action ``2 p - 1``."""
    action = np.clip(2.0 * np.asarray(targets, dtype=np.float64) - 1.0, -1.0, 1.0).astype(np.float32)
    return (action.astype(np.float64) + 1.0) * 0.5


def simulate_moves(vertices: np.ndarray, position: np.ndarray, targets: np.ndarray, step_length: float) -> np.ndarray:
    """Where the env's step (:func:`move_point`) takes a player at
    ``position`` ``(2,)`` for each target ``(K, 2)``: ``(K, 2)`` positions."""
    targets = np.ascontiguousarray(as_sent(np.asarray(targets).reshape(-1, 2)))
    return _simulate_moves(vertices, float(position[0]), float(position[1]), targets, float(step_length))
