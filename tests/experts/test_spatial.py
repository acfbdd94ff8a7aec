"""The LIBERO-Spatial expert (tasks 100-109): the black bowl, wherever it starts, onto the plate.

The default tests run one real LIBERO episode per start that needs its own grasp (on the table, on
the cabinet's top); the sweep over the 50 init states of every task is ``slow``.
"""

from __future__ import annotations

import numpy as np
import pytest
from expert_rollouts import collapse, run_episode, sweep
from expert_rollouts import make_task_env as make_scene

from rcnf_gym.experts import make_expert
from rcnf_gym.experts.spatial import (
    BOWL,
    OUTER_FINGER,
    RIM_SIDES,
    TOP_DRAWER_JOINT,
    WALL_CLEARANCE,
    drawer_wall_clearance,
    footprint_distance,
    rim_side,
    wall_shift,
)

MAX_EXPERT_STEPS = 210  # LIBERO-Spatial's horizon is 220, and 10 idle steps read the success
EXPECTED_PHASES = ["approach", "grasp", "lift", "transport", "place", "release", "retreat"]


def _pose(x: float, y: float, z: float = 0.9) -> np.ndarray:
    return np.array([x, y, z, 0.0, 0.0, 0.0, 1.0])


@pytest.mark.parametrize(
    ("task", "init_state_id"),
    [
        (100, 0),  # between the plate and the ramekin
        (109, 0),  # on top of the cabinet
        (104, 36),  # in the open top drawer, its far rim past the arm's reach
    ],
)
def test_expert_puts_the_bowl_on_the_plate_within_the_horizon(task, init_state_id):
    env = make_scene(task)
    try:
        ep = run_episode(env, task, init_state_id=init_state_id, seed=10000 * task + init_state_id)
    finally:
        env.close()
    assert ep["done"] and ep["steps"] <= MAX_EXPERT_STEPS, ep["steps"]
    assert ep["success"], "LIBERO's On(bowl, plate) false after release, retreat and idling"
    assert collapse(ep["phases"]) == EXPECTED_PHASES
    assert {o for o, p in zip(ep["objects"], ep["phases"], strict=True) if p == "grasp"} == {BOWL}


def test_rim_grasp_prefers_the_near_rim_and_avoids_neighbours():
    clear = {"object_poses": {BOWL: _pose(-0.05, 0.0), "plate_1": _pose(0.05, 0.2)}}
    assert rim_side(BOWL, clear) is RIM_SIDES[0]  # the near rim (towards the robot) when clear
    crowded = {"object_poses": {**clear["object_poses"], "ramekin": _pose(-0.15, 0.0)}}
    side, _ = rim_side(BOWL, crowded)
    assert side[0] >= 0.0  # not the rim next to the ramekin


def test_rim_grasp_ignores_the_support_and_skips_the_rim_out_of_reach():
    # the bowl on the cabinet's top: the cabinet is under it, not beside it
    on_cabinet = {"object_poses": {BOWL: _pose(0.04, -0.26, 1.13), "wooden_cabinet_1": _pose(0.04, -0.26)}}
    assert rim_side(BOWL, on_cabinet) is RIM_SIDES[0]
    # near the table's far edge with a neighbour at the near rim: the far rim is out of reach
    far = {"object_poses": {BOWL: _pose(0.14, 0.0), "cookies_1": _pose(0.0, 0.0)}}
    side, _ = rim_side(BOWL, far)
    assert side[0] <= 0.0 and not np.array_equal(side, [1.0, 0.0])


def test_rim_grasp_keeps_the_hand_off_the_cabinet_s_face():
    # the bowl on the table just in front of the cabinet's face (task 106): its centre is 8 cm
    # outside the cabinet's box, the rim towards the cabinet (-y) puts a finger against it
    scene = {
        "object_poses": {
            BOWL: _pose(0.141, -0.067),
            "wooden_cabinet_1": _pose(0.031, -0.275),
            "cookies_1": _pose(0.059, 0.02),
        }
    }
    assert (
        footprint_distance("wooden_cabinet_1", scene["object_poses"]["wooden_cabinet_1"], [0.141, -0.154])
        == 0.0
    )
    side, _ = rim_side(BOWL, scene)
    assert side[1] >= 0.0
    # turned by 90 degrees, the cabinet's box turns with it
    turned = _pose(0.0, 0.0)
    turned[3:] = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    assert footprint_distance("wooden_cabinet_1", turned, [0.0, 0.14]) == 0.0  # its x, 14.5 cm deep
    assert footprint_distance("wooden_cabinet_1", turned, [-0.14, 0.0]) == pytest.approx(0.012)  # its y
    assert footprint_distance("wooden_cabinet_1", _pose(0.0, 0.0), [-0.14, 0.0]) == 0.0  # unturned


def test_rim_grasp_is_in_reach_again_over_the_plate():
    # beside the cabinet's face with the cookie box at its near rim, the bowl's clearest rim is +y;
    # but that grasp puts the hand 4.7 cm beyond the plate's centre at the release, out of reach
    poses = {
        BOWL: _pose(0.143, -0.069),
        "wooden_cabinet_1": _pose(0.031, -0.261),
        "cookies_1": _pose(0.03, -0.02),
    }
    side, _ = rim_side(BOWL, {"object_poses": poses})
    assert side[1] > 0.0  # without the plate
    side, _ = rim_side(BOWL, {"object_poses": {**poses, "plate_1": _pose(0.047, 0.207)}})
    assert side[1] <= 0.0


def test_rim_grasp_in_the_open_drawer_moves_the_outer_finger_off_its_walls():
    # task 104, init state 0: the bowl near the drawer's side wall, whose top the open outer finger
    # of the near-rim grasp landed on (the descent stopped 4 cm above the grasp)
    cabinet = np.array([0.036, -0.274, 0.905, 0.0, 0.0, 0.971, 0.238])
    bowl = np.array([0.085, -0.13, 1.063])
    info = {
        "object_poses": {BOWL: np.array([*bowl, 0, 0, 0, 1]), "wooden_cabinet_1": cabinet},
        "articulations": {TOP_DRAWER_JOINT: -0.155},
    }
    side = RIM_SIDES[0][0]
    finger = bowl[:2] + OUTER_FINGER * side
    assert 0.0 < drawer_wall_clearance(info, bowl, finger) < WALL_CLEARANCE
    move = wall_shift(info, bowl, side)
    assert 0.0 < np.linalg.norm(move) <= 0.03
    assert drawer_wall_clearance(info, bowl, finger + move) >= WALL_CLEARANCE
    # on the cabinet's top, or on the table, no drawer wall is near: the grasp stays where it is
    on_top = np.array([0.036, -0.25, 1.13])
    assert drawer_wall_clearance(info, on_top, on_top[:2]) == np.inf
    assert not np.any(wall_shift(info, on_top, side))
    on_table = np.array([0.1, 0.1, 0.9])
    assert not np.any(wall_shift(info, on_table, side))


def test_params_are_seeded():
    a, b, c = make_expert(103, seed=3), make_expert(103, seed=3), make_expert(103, seed=4)
    assert a.params == b.params and a.params != c.params


@pytest.mark.slow
@pytest.mark.parametrize("task", range(100, 110))
def test_success_rate_over_all_init_states(task):
    results = sweep(task)
    failed = {i: r["steps"] for i, r in results.items() if not r["success"]}
    assert len(failed) <= 2, f"task {task}: failed init states (expert steps) {failed}"  # >= 96%
