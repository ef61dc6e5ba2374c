"""Obstacles: polygon validation, distances, and the ORCA half-planes against RVO2."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rlorca.obstacles import ObstacleMap, Polygon, default_obstacle_range, obstacle_lines

SQUARE = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]
TAU_OBST = 2.0  # [s]
DT = 0.05  # [s]


# -- validation --------------------------------------------------------------------------------


@pytest.mark.parametrize("vertices, message", [
    ([[0, 0], [1, 0]], "at least 3 vertices, got 2"),
    ([[0, 0], [1, 0], [1, 1], [0, 1], [1, 0]], "repeats vertex 1"),
    ([[0, 0], [1, 1], [1, 0], [0, 1]], "intersects itself: edge 0"),  # a bow tie
    ([[0, 0], [0, 1], [1, 1], [1, 0]], "clockwise"),
    ([[0, 0], [2, 0], [1, 0]], "fold back"),
    ([[0, 0], [1, 0], [float("nan"), 1]], "finite"),
    ([0, 1, 2], "list of [x, y] pairs"),
])
def test_bad_polygons_are_refused_saying_why(vertices, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Polygon(vertices)


def test_a_valid_polygon_keeps_its_vertices_and_area():
    poly = Polygon(SQUARE)
    assert poly.area == 4.0
    assert poly.to_list() == SQUARE
    # An L (non-convex) with a collinear vertex is fine.
    ell = Polygon([[0, 0], [1, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]])
    assert ell.area == 3.0
    m = ObstacleMap.of([ell])
    assert m.convex.tolist() == [True, True, True, True, False, True, True]


# -- distances ---------------------------------------------------------------------------------


def test_signed_distances_by_hand():
    m = ObstacleMap.of([SQUARE, [[3, 0], [4, 0], [3, 1]]])
    pts = np.array([[0.0, 0.0], [0.0, 1.5], [2.0, 2.0], [3.25, 0.25], [2.0, 0.0]])
    # centre of the square: 1 m deep; above it: 0.5 m; off its corner: sqrt(2); inside the
    # triangle, 0.25 m from its bottom edge; between the two: 1 m to each.
    np.testing.assert_allclose(m.signed_distances(pts), [-1.0, 0.5, math.sqrt(2), -0.25, 1.0], atol=1e-15)
    assert m.polygon_distances(pts).shape == (5, 2)
    assert ObstacleMap.of([]).signed_distances(pts).tolist() == [math.inf] * 5


def test_segment_clearance_by_hand():
    m = ObstacleMap.of([SQUARE])
    assert m.segment_clearance([-3, 2], [3, 2]) == pytest.approx(1.0)  # passes 1 m above
    assert m.segment_clearance([-3, 0], [3, 0]) == 0.0  # straight through
    assert m.segment_clearance([2, 2], [3, 3]) == pytest.approx(math.sqrt(2))  # off the corner
    assert m.segment_clearance([1.5, -3], [1.5, 3]) == pytest.approx(0.5)  # alongside


def test_edges_in_range_are_the_visible_ones_nearest_first():
    m = ObstacleMap.of([SQUARE])
    # From (0, -2) the bottom edge (vertex 0 to 1) is 1 m away and faces the agent; the side
    # edges are sqrt(2) away, but the agent is not right of their lines (x > 1 for the
    # right edge, x < -1 for the left one): it cannot see them, so only the bottom one.
    assert m.edges_in_range([0.0, -2.0], 5.0) == [(1.0, 0)]
    # From (2, -2) both the bottom and the right edge face it, each sqrt(2) away: lower index first.
    assert m.edges_in_range([2.0, -2.0], 5.0) == [(pytest.approx(2.0), 0), (pytest.approx(2.0), 1)]
    assert m.edges_in_range([2.0, -2.0], 1.0) == []


# -- half-planes by hand -----------------------------------------------------------------------


def test_driving_at_a_wall_is_cut_off_by_its_edge():
    # A wall 2 m ahead (the square's left edge at x = -1, agent at x = -3 driving +x at
    # 1.5 m/s), radius 0.5, horizon 2 s: the cut-off line is the edge seen from the agent,
    # scaled by 1 / tau and moved back by r / tau: v_x <= (2 - 0.5) / 2 = 0.75 m/s.
    lines = obstacle_lines([-3.0, 0.0], [1.5, 0.0], 0.5, ObstacleMap.of([SQUARE]), TAU_OBST, 10.0)
    assert len(lines.points) == 1
    np.testing.assert_allclose(lines.directions[0], [0.0, 1.0], atol=1e-15)  # left of +y is -x
    np.testing.assert_allclose(lines.points[0, 0], 0.75, atol=1e-15)
    assert lines.slack(np.array([0.74, 0.0]))[0] > 0 > lines.slack(np.array([0.76, 0.0]))[0]


def test_touching_a_wall_allows_only_moving_away():
    lines = obstacle_lines([-1.2, 0.0], [1.0, 0.0], 0.25, ObstacleMap.of([SQUARE]), TAU_OBST, 10.0)
    np.testing.assert_allclose(lines.points[0], [0.0, 0.0])
    assert lines.slack(np.array([-0.1, 0.3]))[0] > 0 > lines.slack(np.array([0.1, 0.3]))[0]
    # With a push rate of 10 / s, 0.05 m inside the disc: away at 0.5 m/s at least.
    pushed = obstacle_lines([-1.2, 0.0], [1.0, 0.0], 0.25, ObstacleMap.of([SQUARE]), TAU_OBST, 10.0, push_rate=10.0)
    np.testing.assert_allclose(pushed.points[0], [-0.5, 0.0], atol=1e-12)
    assert pushed.slack(np.array([-0.49, 0.3]))[0] < 0 < pushed.slack(np.array([-0.51, 0.3]))[0]
    # Off a corner (vertex contact), along the line from the corner: 0.15 m inside at 10 / s.
    corner = obstacle_lines([-1.0 - 0.1 / math.sqrt(2)] * 2, [0.0, 0.0], 0.25, ObstacleMap.of([SQUARE]), TAU_OBST,
                            10.0, push_rate=10.0)
    np.testing.assert_allclose(corner.points[0], [-1.5 / math.sqrt(2)] * 2, atol=1e-12)


def test_out_of_range_and_behind_edges_give_nothing():
    m = ObstacleMap.of([SQUARE])
    assert len(obstacle_lines([-5.0, 0.0], [1.0, 0.0], 0.25, m, TAU_OBST, 3.0).points) == 0
    assert default_obstacle_range(2.0, 1.0, 0.25) == 2.25


# -- cross-check against RVO2 ------------------------------------------------------------------


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(float)


def star_polygon(rng, centre, size):
    """A random simple polygon, counter-clockwise: sorted angles, random radii (star-shaped
    around ``centre``, so simple); convex or not."""
    n = int(rng.integers(3, 8))
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    gaps = lambda a: np.diff(np.r_[a, a[0] + 2 * np.pi])  # noqa: E731
    while gaps(angles).min() < 0.3 or gaps(angles).max() >= np.pi:  # the centre inside
        angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    radii = size * (rng.uniform(0.4, 1.0, n) if rng.random() < 0.6 else np.ones(n))
    return f32(centre + radii[:, None] * np.column_stack([np.cos(angles), np.sin(angles)]))


def random_world(rng):
    """1-3 separate polygons and an agent outside them, sometimes touching one."""
    polygons, centres = [], []
    for _ in range(int(rng.integers(1, 4))):
        for _ in range(100):
            c = rng.uniform(-3, 3, 2)
            if all(np.linalg.norm(c - o) > 2.4 for o in centres):
                break
        centres.append(c)
        polygons.append(star_polygon(rng, c, rng.uniform(0.5, 1.2)))
    radius = float(f32(rng.uniform(0.1, 0.5)))
    m = ObstacleMap.of([Polygon(p) for p in polygons])
    candidates = f32(rng.uniform(-4.5, 4.5, (400, 2)))
    gap = m.signed_distances(candidates)
    fits = (gap > 0.02) & ((gap < radius) | (rng.random(400) < 0.5))
    position = candidates[np.argmax(fits)]
    velocity = f32(rng.uniform(-1.5, 1.5, 2))
    max_speed = float(f32(rng.uniform(0.5, 2.0)))
    return polygons, position, velocity, radius, max_speed


def straighten(walk, original):
    """``walk`` with each point RVO2 added (not one of the ``original`` vertices) projected
    onto the original edge it splits."""
    is_original = np.array([any(np.array_equal(w, o) for o in original) for w in walk])
    out = walk.copy()
    n = len(walk)
    for k in np.flatnonzero(~is_original):
        a = next(walk[(k - j) % n] for j in range(1, n) if is_original[(k - j) % n])
        b = next(walk[(k + j) % n] for j in range(1, n) if is_original[(k + j) % n])
        t = np.dot(walk[k] - a, b - a) / np.dot(b - a, b - a)
        out[k] = a + t * (b - a)
    return out


def rvo2_obstacle_lines(pyrvo, polygons, position, velocity, radius, max_speed, tau):
    """RVO2's obstacle lines of a lone agent, and its obstacles after its k-d tree split
    some edges (walked back into polygons, split points included). RVO2 holds a split
    point, computed in float32, as a convex vertex; it is put back on its edge exactly here,
    so that it is straight (convex) for us too."""
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(DT)
    firsts = [sim.add_obstacle([tuple(v) for v in poly]) for poly in polygons]
    sim.process_obstacles()
    # neighborDist, maxNeighbors, timeHorizon, timeHorizonObst, radius, maxSpeed
    sim.set_agent_defaults(10.0, 10, 2.0, tau, radius, max_speed)
    sim.add_agent(tuple(position))
    sim.set_agent_velocity(0, tuple(velocity))
    sim.set_agent_pref_velocity(0, tuple(velocity))
    sim.do_step()
    split = []
    for first in firsts:
        walk, v = [], first
        while True:
            walk.append(sim.get_obstacle_vertex(v).to_tuple())
            v = sim.get_next_obstacle_vertex(v)
            if v == first:
                break
        split.append(straighten(np.array(walk, dtype=float), polygons[len(split)]))
    points, directions = [], []
    for k in range(sim.get_agent_num_orca_lines(0)):
        direction, point = sim.get_agent_orca_line(0, k)
        points.append(point)
        directions.append(direction)
    return split, np.array(points).reshape(-1, 2), np.array(directions).reshape(-1, 2)


def same_lines(ours, rvo_points, rvo_dirs):
    """Equal to the tolerance of the agents' lines (tests/test_orca.py): float32 in RVO2."""
    if len(ours.points) != len(rvo_points):
        return False
    scale = 1.0 + np.abs(ours.points).max(initial=0.0)
    return (np.allclose(ours.points, rvo_points, rtol=0, atol=2e-5 * scale)
            and np.allclose(ours.directions, rvo_dirs, rtol=0, atol=2e-5))


def tie_orders(edges):
    """Every order of ``edges [(dist_sq, vertex)]`` that permutes only equally near ones."""
    groups = [[v for _, v in group] for _, group in itertools.groupby(edges, key=lambda e: round(e[0], 9))]
    return [sum(choice, []) for choice in itertools.product(*(map(list, itertools.permutations(g)) for g in groups))]


def test_lines_match_rvo2_on_random_worlds():
    pyrvo = pytest.importorskip("pyrvo")
    rng = np.random.default_rng(18)
    seen = {"lines": 0, "contact": 0, "non-convex": 0, "split": 0, "none": 0}
    for case in range(1000):
        polygons, position, velocity, radius, max_speed = random_world(rng)
        tau = float(f32(rng.choice([1.0, 2.0, 5.0])))
        split, rvo_points, rvo_dirs = rvo2_obstacle_lines(
            pyrvo, polygons, position, velocity, radius, max_speed, tau)
        m = ObstacleMap.of([Polygon(p) for p in split])
        range_ = default_obstacle_range(tau, max_speed, radius)
        ours = obstacle_lines(position, velocity, radius, m, tau, range_)
        if not same_lines(ours, rvo_points, rvo_dirs):
            # Equally near edges (those meeting at the nearest vertex): RVO2 takes them in
            # its k-d tree's order, which can change which of them the others cover.
            orders = tie_orders(m.edges_in_range(position, range_))
            matching = [order for order in orders
                        if same_lines(obstacle_lines(position, velocity, radius, m, tau, range_, order),
                                      rvo_points, rvo_dirs)]
            assert len(orders) > 1 and matching, f"case {case}: {ours} against RVO2 {rvo_points}, {rvo_dirs}"
        seen["lines"] += len(rvo_points)
        seen["none"] += len(rvo_points) == 0
        seen["contact"] += bool(np.any(np.all(ours.points == 0.0, axis=1)))
        seen["non-convex"] += not m.convex.all()
        seen["split"] += sum(map(len, split)) > sum(map(len, polygons))
    for name, count in seen.items():
        assert count >= 10, f"the random worlds hit {name} only {count} times: {seen}"


def test_velocities_with_obstacles_and_agents_match_rvo2():
    """RVO2's whole step with obstacles: its obstacle lines first, then the agents', and the
    LP keeping the obstacle lines whole when the others leave no room (linearProgram3)."""
    pyrvo = pytest.importorskip("pyrvo")
    from rlorca.linear_program import solve_velocity
    from rlorca.orca import Lines, orca_lines

    rng = np.random.default_rng(81)
    outcomes = {"feasible": 0, "infeasible": 0, "with obstacle lines": 0}
    for case in range(300):
        polygons, position, velocity, radius, max_speed = random_world(rng)
        m0 = ObstacleMap.of([Polygon(p) for p in polygons])
        k = int(rng.integers(1, 5))
        candidates = f32(position + rng.uniform(-2, 2, (100, 2)))
        others = candidates[m0.signed_distances(candidates) > radius][:k]
        nbr_pos = np.array(others).reshape(-1, 2)
        nbr_vel = f32(rng.uniform(-1, 1, (len(nbr_pos), 2)))
        preferred = f32(rng.uniform(-1.5, 1.5, 2))
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(DT)
        firsts = [sim.add_obstacle([tuple(v) for v in poly]) for poly in polygons]
        sim.process_obstacles()
        sim.set_agent_defaults(10.0, 10, 2.0, TAU_OBST, radius, max_speed)
        for j, p in enumerate([position, *nbr_pos]):
            sim.add_agent(tuple(p))
            v = velocity if j == 0 else nbr_vel[j - 1]
            sim.set_agent_velocity(j, tuple(v))
            sim.set_agent_pref_velocity(j, tuple(preferred if j == 0 else v))
        sim.do_step()
        split = []
        for first in firsts:
            walk, v = [], first
            while True:
                walk.append(sim.get_obstacle_vertex(v).to_tuple())
                v = sim.get_next_obstacle_vertex(v)
                if v == first:
                    break
            split.append(straighten(np.array(walk, dtype=float), polygons[len(split)]))
        m = ObstacleMap.of([Polygon(p) for p in split])
        obst = obstacle_lines(position, velocity, radius, m, TAU_OBST,
                              default_obstacle_range(TAU_OBST, max_speed, radius))
        n_agent_lines = sim.get_agent_num_agent_neighbors(0)
        order = [sim.get_agent_agent_neighbor(0, i) - 1 for i in range(n_agent_lines)]
        agents = orca_lines(position, velocity, radius, nbr_pos[order], nbr_vel[order], np.full(len(order), radius),
                            2.0, DT)
        rvo_n_obst = sim.get_agent_num_orca_lines(0) - n_agent_lines
        if rvo_n_obst != len(obst.points):
            continue  # equally near edges in another order (see above): other lines
        lines = Lines(np.vstack([obst.points, agents.points]), np.vstack([obst.directions, agents.directions]))
        chosen, feasible = solve_velocity(lines, preferred, max_speed, hard=len(obst.points))
        rvo_velocity = np.array(sim.get_agent_velocity(0).to_tuple())
        outcomes["with obstacle lines"] += len(obst.points) > 0
        scale = 1.0 + np.abs(lines.points).max(initial=0.0)
        if feasible:
            outcomes["feasible"] += 1
            np.testing.assert_allclose(chosen, rvo_velocity, rtol=0, atol=2e-5 * scale, err_msg=f"case {case}")
        else:
            outcomes["infeasible"] += 1
            # As for the agents' lines alone (tests/test_orca.py): float32 ties move the
            # optimum along a bisector; where RVO2 stays inside its speed circle, close.
            if np.linalg.norm(rvo_velocity) <= max_speed + 1e-3:
                np.testing.assert_allclose(chosen, rvo_velocity, atol=1e-2, err_msg=f"case {case}")
    for name, count in outcomes.items():
        assert count >= 10, f"the random cases hit {name} only {count} times: {outcomes}"


@pytest.mark.skipif(not __import__("rlorca.obstacles").obstacles._FAST, reason="the compiled kernel is not built")
def test_compiled_distances_equal_the_numpy_references_on_random_worlds():
    # The routes' sight tests run the compiled segment clearance and signed distance; they
    # are the references' arithmetic term for term (up to the last bit of a sum).
    rng = np.random.default_rng(11)
    for _ in range(300):
        polygons, *_ = random_world(rng)
        m = ObstacleMap.of([Polygon(p) for p in polygons])
        points = rng.uniform(-4.5, 4.5, (20, 2))
        points[:3] = m.points[rng.integers(0, len(m.points), 3)]  # on a vertex
        for p, q in zip(points, np.roll(points, 1, axis=0)):
            if rng.random() < 0.1:
                q = p.copy()  # a segment of length 0
            assert m.segment_clearance(p, q) == pytest.approx(m.segment_clearance_reference(p, q), abs=1e-12)
            assert (m.segment_clearance(p, q) == 0.0) == (m.segment_clearance_reference(p, q) == 0.0)
            assert m.signed_distance(p) == pytest.approx(float(m.signed_distances(p)), abs=1e-12)
