"""The built-in scenarios with obstacles, and the layout checks every map passes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlorca.dynamics.bicycle import BicycleParams
from rlorca.obstacle_scenarios import LayoutError, box, check_layout
from rlorca.obstacles import ObstacleMap
from rlorca.scenarios import make_scenario

R = 0.25  # [m] the default radius: D = 0.5 m


@pytest.mark.parametrize("name, agents", [("corridor", 12), ("doorway", 12), ("crossing", 16), ("blocks", 100)])
def test_each_map_is_valid_and_every_goal_reachable(name, agents):
    s = make_scenario(name)
    assert s.agents == agents and s.obstacles
    routes = check_layout(s.starts, s.goals, R, s.obstacle_map)  # raises if not
    assert len(routes) == agents
    assert np.all(s.obstacle_map.signed_distances(s.starts[:, :2]) > R)
    # Scaled the same way, each map is the same in diameters.
    big = make_scenario(name, bike=BicycleParams(radius=0.5))
    np.testing.assert_allclose(big.starts[:, :2], 2 * s.starts[:, :2])


def test_corridor_by_hand():
    s = make_scenario("corridor", agents=4)
    # Walls 3 D = 1.5 m apart, 16 D = 8 m long, 1 D thick.
    np.testing.assert_allclose(s.obstacles[0].vertices, [[-4, 0.75], [4, 0.75], [4, 1.25], [-4, 1.25]])
    # Two per side in one column 2 D = 1 m before each mouth, facing it; the goals mirrored.
    np.testing.assert_allclose(s.starts, [[-5, -0.625, 0, 0], [-5, 0.625, 0, 0],
                                          [5, -0.625, math.pi, 0], [5, 0.625, math.pi, 0]])
    np.testing.assert_allclose(s.goals, [[5, -0.625], [5, 0.625], [-5, -0.625], [-5, 0.625]])


def test_crossing_flows_keep_right_and_leaders_go_farthest():
    s = make_scenario("crossing", agents=8)
    # Eastbound file on y = -0.5 (the right-hand lane of a 2 m road), from 1.75 m out.
    np.testing.assert_allclose(s.starts[:2, :2], [[-1.75, -0.5], [-3.0, -0.5]])
    np.testing.assert_allclose(s.goals[:2], [[3.0, -0.5], [1.75, -0.5]])
    # Northbound on x = +0.5.
    np.testing.assert_allclose(s.starts[2, :3], [0.5, -1.75, math.pi / 2], atol=1e-15)


def test_blocks_is_rvo2s_example_scaled_to_the_radius():
    s = make_scenario("blocks")
    # RVO2: agent (55 + 10 i, 55 + 10 j) at radius 2; here radius 0.25, so times 1/8.
    np.testing.assert_allclose(s.starts[:2, :2], [[55 / 8, 55 / 8], [55 / 8, 65 / 8]])
    np.testing.assert_allclose(s.goals[0], [-55 / 8, -55 / 8])
    np.testing.assert_allclose(sorted(map(tuple, s.obstacles[1].vertices.tolist())),
                               sorted([(10 / 8, 10 / 8), (40 / 8, 10 / 8), (40 / 8, 40 / 8), (10 / 8, 40 / 8)]))
    with pytest.raises(ValueError, match="multiple of 4"):
        make_scenario("blocks", agents=10)


def test_layout_errors_name_the_entry():
    m = ObstacleMap.of([box(-1, -1, 1, 1)])
    goals = np.array([[5.0, 0.0], [5.0, 2.0]])
    with pytest.raises(LayoutError, match=r"agents\[1\]\.start: \(0, 0\) is inside obstacles\[0\]") as err:
        check_layout(np.array([[-3.0, 0.0], [0.0, 0.0]]), goals, R, m)
    assert err.value.entry == "agents[1].start"
    with pytest.raises(LayoutError, match=r"agents\[0\]\.goal: \(1.1, 0\) is 0.15 m into obstacles\[0\]"):
        check_layout(np.array([[-3.0, 0.0], [-3.0, 2.0]]), np.array([[1.1, 0.0], [5, 2]]), R, m)
    with pytest.raises(LayoutError, match=r"agents\[1\]\.start: \(-3, 0.4\) overlaps agents\[0\]\.start by 0.1 m"):
        check_layout(np.array([[-3.0, 0.0], [-3.0, 0.4]]), goals, R, m)
    with pytest.raises(LayoutError, match=r"agents\[1\]\.goal: \(5, 0.3\) overlaps agents\[0\]\.goal"):
        check_layout(np.array([[-3.0, 0.0], [-3.0, 2.0]]), np.array([[5.0, 0.0], [5.0, 0.3]]), R, m)
    walled = ObstacleMap.of([box(-1, -1, 1, -0.8), box(-1, 0.8, 1, 1), box(-1, -0.8, -0.8, 0.8), box(0.8, -0.8, 1, 0.8)])
    with pytest.raises(LayoutError, match=r"agents\[1\]\.goal: no route from \(-3, 2\) to \(0, 0\)"):
        check_layout(np.array([[-3.0, 0.0], [-3.0, 2.0]]), np.array([[5.0, 0.0], [0.0, 0.0]]), R, walled)
