"""GeodesicSteering: a learned player's target point played as a waypoint (pebs.baselines.steering)."""

import numpy as np
import pytest
import torch
from player_helpers import COMB, V, env_move, hand_bank, observe

from pebs.baselines.steering import GeodesicSteering
from pebs.config import EnvConfig
from pebs.world.navigation import GeodesicController, PolygonCache, check_steering, geodesic_step


def steer(steering, own, waypoint, index, first):
    td = observe("pursuer", own, False, None, index, first)
    td["pursuer", "action"] = torch.tensor(2.0 * np.asarray(waypoint)[None] - 1.0, dtype=torch.float32)
    return steering(td)["pursuer", "action"][0].double().numpy()


def test_a_waypoint_behind_a_wall_is_walked_to_along_the_geodesic():
    bank, (comb,) = hand_bank(COMB)
    steering = GeodesicSteering("pursuer", bank, EnvConfig())
    polygon = PolygonCache.for_bank(bank).get(comb)
    own, waypoint = np.array([0.12, 0.5]), np.array([0.4, 0.8])  # in the next tooth: the wall at x = 0.2 between
    position, straight = own, own
    for t in range(40):
        straight = env_move(COMB, straight, 2.0 * waypoint - 1.0)
        action = steer(steering, position, waypoint, comb, t == 0)
        expected = geodesic_step(polygon, position.astype(np.float32).astype(np.float64), waypoint, V)
        np.testing.assert_allclose(action, 2.0 * expected - 1.0, atol=1e-6)
        position = env_move(COMB, position, action)
    # straight steps end against the wall of the first tooth; the steered player is at the waypoint
    assert straight[0] < 0.2 and np.hypot(*(straight - waypoint)) > 0.2
    np.testing.assert_allclose(position, waypoint, atol=1e-5)


def test_a_waypoint_in_sight_within_a_step_is_the_action_unchanged():
    bank, (comb,) = hand_bank(COMB)
    steering = GeodesicSteering("pursuer", bank, EnvConfig())
    action = steer(steering, np.array([0.5, 0.2]), np.array([0.51, 0.21]), comb, True)
    np.testing.assert_array_equal(action.astype(np.float32), np.float32(2.0 * np.array([0.51, 0.21]) - 1.0))


def test_a_player_that_did_not_move_towards_its_waypoint_aims_back_into_w():
    bank, (comb,) = hand_bank(COMB)
    steering = GeodesicSteering("pursuer", bank, EnvConfig())
    polygon = PolygonCache.for_bank(bank).get(comb)
    own, waypoint = np.array([0.5, 0.2]), np.array([0.9, 0.8])
    first = steer(steering, own, waypoint, comb, True)
    again = steer(steering, own, waypoint, comb, False)  # the step did not move it
    np.testing.assert_allclose(again, 2.0 * geodesic_step(polygon, own, waypoint, V, stuck=True) - 1.0, atol=1e-6)
    assert not np.allclose(first, again)
    # a new episode in the same spot is not stuck
    np.testing.assert_allclose(steer(steering, own, waypoint, comb, True), first, atol=1e-6)


def test_a_row_that_does_not_move_now_keeps_its_target_and_what_tells_it_stuck():
    bank, (comb,) = hand_bank(COMB)
    polygon = PolygonCache.for_bank(bank).get(comb)
    controller = GeodesicController(PolygonCache.for_bank(bank), V)
    own, waypoint, index = np.array([[0.5, 0.2]]), np.array([[0.9, 0.8]]), np.array([comb])
    yes, no = np.array([True]), np.array([False])
    controller.steps(waypoint, own, index, episode_start=yes)
    held = controller.steps(waypoint, own, index, episode_start=no, rows=no)  # an ended row: not stepped
    np.testing.assert_array_equal(held, waypoint)
    stuck = controller.steps(waypoint, own, index, episode_start=no)  # still where it was: stuck
    np.testing.assert_allclose(stuck[0], geodesic_step(polygon, own[0], waypoint[0], V, stuck=True))
    assert not np.allclose(stuck[0], geodesic_step(polygon, own[0], waypoint[0], V))


def test_the_step_covers_the_envs_moves_per_step():
    bank, (comb,) = hand_bank(COMB)
    polygon = PolygonCache.for_bank(bank).get(comb)
    steering = GeodesicSteering("pursuer", bank, EnvConfig(action_repeat=3))
    own, waypoint = np.array([0.12, 0.5]), np.array([0.4, 0.8])
    np.testing.assert_allclose(
        steer(steering, own, waypoint, comb, True),
        2.0 * geodesic_step(polygon, own.astype(np.float32).astype(np.float64), waypoint, 3 * V) - 1.0,
        atol=1e-6,
    )


def test_an_unknown_steering_is_a_clear_error():
    assert check_steering("geodesic", "pursuer.steering") == "geodesic"
    with pytest.raises(ValueError, match=r"pursuer.steering='sideways' is not a steering; use straight or geodesic"):
        check_steering("sideways", "pursuer.steering")
