"""Routes around obstacles: cases checked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlorca.obstacles import ObstacleMap
from rlorca.routes import NoRoute, RouteFollower, RoutePlanner, RouteParams, advance, corner_points, plan_routes

SQUARE = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]
PARAMS = RouteParams(clearance=0.25)  # with radius 0.25: 0.5 m from the walls


def box(x0, y0, x1, y1):
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def room_with_door(door):
    """A 4 x 4 m room of 0.2 m walls around the origin, a ``door`` [m] wide gap centred in
    its bottom wall."""
    return ObstacleMap.of([
        box(-2.2, 2.0, 2.2, 2.2), box(-2.2, -2.0, -2.0, 2.0), box(2.0, -2.0, 2.2, 2.0),
        box(-2.2, -2.2, -door / 2, -2.0), box(door / 2, -2.2, 2.2, -2.0),
    ])


def test_corners_of_a_grown_square():
    corners = corner_points(ObstacleMap.of([SQUARE]), 0.5)
    np.testing.assert_allclose(corners, [[-1.5, -1.5], [1.5, -1.5], [1.5, 1.5], [-1.5, 1.5]], atol=1e-15)


def test_no_obstacles_or_a_clear_view_goes_straight():
    goal = np.array([3.0, 0.5])
    np.testing.assert_array_equal(RoutePlanner(ObstacleMap.of([])).route([-3, 0.5], goal, 0.25), [goal])
    np.testing.assert_array_equal(RoutePlanner(ObstacleMap.of([SQUARE]), PARAMS).route([-3, 2], [3, 2], 0.25),
                                  [[3, 2]])


def test_round_a_square_over_the_shorter_side():
    # From (-3, 0.5) to (3, 0.5) behind a 2 m square: over the top corners (-1.5, 1.5) and
    # (1.5, 1.5), 2 * sqrt(1.5^2 + 1^2) + 3 = 6.61 m; under the bottom would be 8 m.
    route = RoutePlanner(ObstacleMap.of([SQUARE]), PARAMS).route([-3, 0.5], [3, 0.5], 0.25)
    np.testing.assert_allclose(route, [[-1.5, 1.5], [1.5, 1.5], [3, 0.5]], atol=1e-12)
    legs = np.linalg.norm(np.diff(np.vstack([[-3, 0.5], route]), axis=0), axis=1)
    assert legs.sum() == pytest.approx(2 * math.sqrt(1.5**2 + 1) + 3)


def test_a_narrow_door_is_taken_with_the_radius_alone():
    # A 0.7 m door: a 0.25 m disc keeping 0.25 m more (1 m needed) cannot pass it, but it
    # fits with its radius alone (0.5 m), so the route goes through the door's corners.
    m = room_with_door(0.7)
    route = RoutePlanner(m, PARAMS).route([0.0, -4.0], [0.0, 0.0], 0.25)
    assert route[-1].tolist() == [0.0, 0.0]
    for a, b in zip(np.vstack([[0, -4], route[:-1]]), route):
        assert m.segment_clearance(a, b) >= 0.25 - 1e-9
    # A 0.4 m door is too narrow even for that.
    with pytest.raises(NoRoute, match=r"no route from \(0, -4\) to \(0, 0\).*radius 0.25"):
        RoutePlanner(room_with_door(0.4), PARAMS).route([0.0, -4.0], [0.0, 0.0], 0.25)
    with pytest.raises(NoRoute, match="agent 1: no route"):
        plan_routes(room_with_door(0.4), np.array([[0, -4], [1, -4]]), np.array([[0, -5], [0, 0]]), 0.25)


def test_a_start_near_a_wall_may_leave_along_it():
    # The start is 0.3 m from the square, closer than the 0.5 m asked for: leaving it
    # parallel to the wall keeps those 0.3 m, which is allowed.
    route = RoutePlanner(ObstacleMap.of([SQUARE]), PARAMS).route([-1.3, 0.0], [-1.3, 3.0], 0.25)
    np.testing.assert_allclose(route, [[-1.3, 3.0]])


def test_advance_past_reached_or_passed_waypoints_with_the_next_in_sight():
    m = ObstacleMap.of([SQUARE])
    route = np.array([[-1.5, 1.5], [1.5, 1.5], [3, 0.5]])
    # At the start, short of the first corner point.
    assert advance(m, route, 0, [-3, 0.5], 0.25, PARAMS) == 0
    # Within the radius of the first corner point, it is reached; the goal is still hidden.
    assert advance(m, route, 0, [-1.5, 1.4], 0.25, PARAMS) == 1
    # Past the first corner point (x > -1.5) with the second in sight: aim at the second;
    # past that too with the goal in sight: aim at the goal.
    assert advance(m, route, 0, [-1.2, 1.8], 0.25, PARAMS) == 1
    assert advance(m, route, 0, [2.0, 1.6], 0.25, PARAMS) == 2
    # Past the first corner's line but on the square's far side, the second is hidden: stay.
    assert advance(m, route, 0, [-1.4, -0.5], 0.25, PARAMS) == 0
    assert advance(m, route, 2, [-3, 0.5], 0.25, PARAMS) == 2


def corridor_walls():
    """Two walls 0.5 m thick either side of a corridor 1.5 m wide along x in [-4, 4]: the
    way through it, and the ways round either wall."""
    return ObstacleMap.of([box(-4, 0.75, 4, 1.25), box(-4, -1.25, 4, -0.75)])


def test_an_agent_pushed_out_of_sight_of_its_waypoint_plans_again():
    m = corridor_walls()
    follower = RouteFollower(m, 0.25, PARAMS)
    start, goal = np.array([[-5.0, 1.6]]), np.array([[5.0, 1.6]])
    first = follower.targets(start, goal)
    # From above the top wall the route goes over it: the corner first.
    assert first[0, 1] > 1.25 and follower.replans == 0
    over = follower.routes[0].copy()
    # Still in sight of that corner a little way on: no new plan, the same route.
    follower.targets(np.array([[-4.8, 1.7]]), goal)
    assert follower.replans == 0 and np.array_equal(follower.routes[0], over)
    # Pushed into the corridor, where the top wall hides the corner: it plans from there,
    # straight along the corridor and out to the goal.
    inside = follower.targets(np.array([[-3.0, 0.0]]), goal)
    assert follower.replans == 1
    assert m.segment_clearance(np.array([-3.0, 0.0]), inside[0]) >= 0.25
    assert np.all(np.abs(follower.routes[0][:-1, 1]) < 0.75)  # its corners are inside the corridor
    # Then it goes on as planned: no new plan while the waypoint stays in sight.
    follower.targets(np.array([[-2.0, 0.0]]), goal)
    assert follower.replans == 1


def test_the_sight_test_is_skipped_only_while_the_agent_cannot_have_lost_sight():
    # The cache: after a test that found the segment c m clear, the next is due once the
    # agent has moved c - radius. Every answer agrees with testing every time.
    m = corridor_walls()
    rng = np.random.default_rng(3)
    cached, fresh = RouteFollower(m, 0.25, PARAMS), RouteFollower(m, 0.25, PARAMS)
    goal = np.array([[5.0, 0.0]])
    position = np.array([[-5.0, 0.0]])
    for _ in range(400):
        position = position + rng.normal(0.0, 0.08, (1, 2))
        if m.signed_distances(position[0]) < 0.26:
            position = np.array([[-5.0, rng.uniform(-3, 3)]])
        fresh._margin[:] = -1.0  # forget: test now
        assert np.array_equal(cached.targets(position, goal), fresh.targets(position, goal))
        assert cached.replans == fresh.replans


def test_a_robot_that_cannot_turn_on_the_spot_goes_round_corners_at_its_turning_radius():
    # A bicycle turning no tighter than 0.8 m goes round the square's corners 0.8 m out
    # from both edges (the arc of radius 0.8 round the vertex is one it can drive), not at
    # the 0.5 m of radius and clearance; a robot that turns on the spot keeps 0.5 m.
    m = ObstacleMap.of([SQUARE])
    np.testing.assert_allclose(corner_points(m, 0.5, wide=0.8), [[-1.8, -1.8], [1.8, -1.8], [1.8, 1.8], [-1.8, 1.8]],
                               atol=1e-15)
    planner = RoutePlanner(m, PARAMS)
    np.testing.assert_allclose(planner.route([-3, 0.5], [3, 0.5], 0.25, turn_radius=0.8),
                               [[-1.8, 1.8], [1.8, 1.8], [3, 0.5]], atol=1e-12)
    np.testing.assert_allclose(planner.route([-3, 0.5], [3, 0.5], 0.25, turn_radius=0.0),
                               [[-1.5, 1.5], [1.5, 1.5], [3, 0.5]], atol=1e-12)
    # Each agent of a follower plans for its own turning radius.
    follower = RouteFollower(m, 0.25, PARAMS, turn_radii=np.array([0.8, 0.0]))
    follower.targets(np.array([[-3.0, 0.5], [-3.0, 0.5]]), np.array([[3.0, 0.5], [3.0, 0.5]]))
    np.testing.assert_allclose(follower.routes[0][0], [-1.8, 1.8], atol=1e-12)
    np.testing.assert_allclose(follower.routes[1][0], [-1.5, 1.5], atol=1e-12)


def test_where_the_turning_radius_leaves_no_room_the_corner_is_as_tight_as_before():
    # A wall 1.2 m above the square (y from 2.2 to 2.4): a top corner point 0.8 m out, at
    # y = 1.8, would lie 0.4 m from it, so the top corners stay 0.5 m out; the bottom ones,
    # with room, are taken 0.8 m out (the wall's own corners, far off, too).
    m = ObstacleMap.of([SQUARE, box(-6.0, 2.2, 6.0, 2.4)])
    corners = corner_points(m, 0.5, wide=0.8)
    assert len(corners) == 8
    assert np.all(m.signed_distances(corners) >= 0.5 - 1e-9)
    square = corners[np.abs(corners[:, 0]) < 3.0]
    np.testing.assert_allclose(square[np.argsort(square[:, 1] * 10 + square[:, 0])],
                               [[-1.8, -1.8], [1.8, -1.8], [-1.5, 1.5], [1.5, 1.5]], atol=1e-12)
    # And where only the tight corners lead through (a door narrower than twice the turning
    # radius), the route still goes through it.
    door = room_with_door(1.2)
    route = RoutePlanner(door, PARAMS).route([0.0, -4.0], [0.0, 0.0], 0.25, turn_radius=0.8)
    for a, b in zip(np.vstack([[0, -4], route[:-1]]), route):
        assert door.segment_clearance(a, b) >= 0.5 - 1e-9


def random_map(rng):
    """1-4 separate star-shaped polygons (convex or not) in a 10 m square."""
    polygons, centres = [], []
    for _ in range(int(rng.integers(1, 5))):
        for _ in range(100):
            c = rng.uniform(-4, 4, 2)
            if all(np.linalg.norm(c - o) > 2.8 for o in centres):
                break
        else:
            break
        centres.append(c)
        n, size = int(rng.integers(3, 8)), rng.uniform(0.5, 1.2)
        angles = np.sort(rng.uniform(0, 2 * np.pi, n))
        while np.diff(np.r_[angles, angles[0] + 2 * np.pi]).min() < 0.3 or \
                np.diff(np.r_[angles, angles[0] + 2 * np.pi]).max() >= np.pi:
            angles = np.sort(rng.uniform(0, 2 * np.pi, n))
        radii = size * (rng.uniform(0.4, 1.0, n) if rng.random() < 0.6 else np.ones(n))
        polygons.append(c + radii[:, None] * np.column_stack([np.cos(angles), np.sin(angles)]))
    return ObstacleMap.of(polygons)


def free_points(rng, m, count, radius):
    points = rng.uniform(-6, 6, (20 * count, 2))
    return points[m.signed_distances(points) > radius][:count]


@pytest.mark.skipif(not __import__("rlorca.routes").routes._FAST, reason="the compiled kernel is not built")
def test_the_compiled_route_step_equals_the_reference():
    # rlorca/_routes.h against RouteFollower.targets_reference on random maps: agents of
    # random radii and turning radii walk at random, are pushed (jumps into places their
    # waypoint is hidden from), get new goals; every target, plan and state the same, to the bit.
    rng = np.random.default_rng(18)
    replans = 0
    for case in range(60):
        m = random_map(rng)
        n = int(rng.integers(1, 6))
        radii = rng.uniform(0.1, 0.4, n) if rng.random() < 0.7 else float(rng.uniform(0.1, 0.4))
        turns = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.3, 0.8, n))
        params = RouteParams(clearance=float(rng.choice([0.0, 0.1, 0.3])))
        fast, ref = (RouteFollower(m, radii, params, turn_radii=turns) for _ in range(2))
        ref.fast = False
        big = float(np.max(radii))
        positions = free_points(rng, m, n, big + 0.05)
        goals = free_points(rng, m, n, big + 0.05)
        if len(positions) < n or len(goals) < n:
            continue
        for _ in range(80):
            a, b = fast.targets(positions, goals), ref.targets(positions, goals)
            assert np.array_equal(a, b), case
            assert fast.replans == ref.replans
            for name in ("index", "goals", "routable", "_tested", "_margin"):
                assert np.array_equal(getattr(fast, name), getattr(ref, name), equal_nan=name == "goals")
            assert all(np.array_equal(p, q) for p, q in zip(fast.routes, ref.routes))
            # A step towards the target, with noise; now and then a push or a new goal.
            step = a - positions
            step *= rng.uniform(0.05, 0.3) / np.maximum(np.linalg.norm(step, axis=1, keepdims=True), 1e-9)
            moved = positions + step + rng.normal(0, 0.05, positions.shape)
            if rng.random() < 0.1:
                moved[int(rng.integers(n))] = rng.uniform(-6, 6, 2)
            ok = m.signed_distances(moved) > big
            positions = np.where(ok[:, None], moved, positions)
            if rng.random() < 0.05:
                fresh = free_points(rng, m, n, big + 0.05)
                if len(fresh) == n:
                    goals = fresh
        replans += fast.replans
    assert replans > 20  # the pushes made them plan again, through the compiled path's return
