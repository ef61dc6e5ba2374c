"""ORCA half-planes: hand-checked cases, reciprocity, and the cross-check against RVO2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlorca.linear_program import solve_velocity
from rlorca.orca import Lines, orca_lines

TAU = 2.0  # [s] time horizon
DT = 0.05  # [s]


def lines_of(position, velocity, radius, nbr_positions, nbr_velocities, nbr_radii, tau=TAU, dt=DT):
    return orca_lines(
        np.asarray(position, float), np.asarray(velocity, float), radius,
        np.asarray(nbr_positions, float).reshape(-1, 2), np.asarray(nbr_velocities, float).reshape(-1, 2),
        np.asarray(nbr_radii, float), tau, dt,
    )


# -- hand-checked single neighbours ----------------------------------------------------------


def test_standing_neighbour_straight_ahead_gives_the_right_leg():
    # Agent at the origin driving (1, 0) at a standing neighbour 1 m ahead, radii 0.25: the
    # velocity obstacle is a cone of half-angle asin(0.5 / 1) = 30 deg. The relative velocity
    # lies on its axis, beyond the cut-off circle, so it leaves through the right leg
    # (RVO2 picks the right leg when det(p, w) = 0); the leg direction points back along the
    # cone, (-cos 30, sin 30); u is the projection of (1, 0) on it minus (1, 0), and the
    # agent takes half of it.
    lines = lines_of([0, 0], [1, 0], 0.25, [[1, 0]], [[0, 0]], 0.25)
    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    np.testing.assert_allclose(lines.directions[0], [-c, s], atol=1e-15)
    u = (np.dot([1, 0], [-c, s])) * np.array([-c, s]) - np.array([1, 0])  # (-0.25, -0.433)
    np.testing.assert_allclose(u, [-0.25, -math.sqrt(3) / 4], atol=1e-15)
    np.testing.assert_allclose(lines.points[0], [0.875, -math.sqrt(3) / 8], atol=1e-15)
    # The current velocity is forbidden; slowing down and veering right is permitted.
    assert lines.slack(np.array([1.0, 0.0]))[0] < 0
    assert lines.slack(np.array([0.5, -0.5]))[0] > 0


def test_slow_approach_is_cut_off_by_the_circle():
    # Neighbour 3 m ahead, standing, agent at 0.5 m/s: the relative velocity is short of the
    # cut-off circle (centre p / tau = (1.5, 0), radius 0.5 / tau = 0.25), 0.75 m/s from its
    # nearest point (1.25, 0). The boundary is perpendicular to x, and the agent may use
    # half the gap: v_x <= 0.5 + 0.375.
    lines = lines_of([0, 0], [0.5, 0], 0.25, [[3, 0]], [[0, 0]], 0.25)
    np.testing.assert_allclose(lines.points[0], [0.875, 0.0], atol=1e-15)
    np.testing.assert_allclose(lines.directions[0], [0.0, 1.0], atol=1e-15)
    assert lines.slack(np.array([0.875 - 1e-9, 0.3]))[0] > 0
    assert lines.slack(np.array([0.875 + 1e-9, 0.3]))[0] < 0


def test_overlapping_discs_push_apart_within_one_step():
    # Centres 0.3 m apart, radii 0.25: 0.2 m of overlap to undo within dt = 0.05 s, i.e. a
    # relative speed of 4 m/s; the agent takes half: v_x <= -2 m/s.
    lines = lines_of([0, 0], [0, 0], 0.25, [[0.3, 0]], [[0, 0]], 0.25)
    np.testing.assert_allclose(lines.points[0], [-2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(lines.directions[0], [0.0, 1.0], atol=1e-15)


@pytest.mark.parametrize(
    "rel_pos, rel_vel",
    [((0, 0), (0, 0)), ((0, 0), (1, 0)), ((2, 0), (1, 0)), ((1e-300, 0), (0, 0))],
    ids=["coincident", "coincident-moving", "w-zero", "tiny-offset"],
)
def test_degenerate_geometry_gives_finite_unit_lines(rel_pos, rel_vel):
    # "w-zero": the relative velocity sits exactly on the cut-off centre p / tau.
    lines = lines_of([0, 0], rel_vel, 0.25, [rel_pos], [[0, 0]], 0.25)
    assert np.all(np.isfinite(lines.points)) and np.all(np.isfinite(lines.directions))
    np.testing.assert_allclose(np.linalg.norm(lines.directions, axis=-1), 1.0, atol=1e-12)


def test_lines_value_type():
    lines = Lines(np.array([[1.0, 2.0]]), np.array([[0.0, 1.0]]))
    np.testing.assert_array_equal(lines.normals, [[-1.0, 0.0]])  # left of +y is -x
    np.testing.assert_allclose(lines.slack(np.array([0.0, 5.0])), [1.0])


# -- reciprocity -----------------------------------------------------------------------------


def test_head_on_agents_get_mirror_image_half_planes():
    # Exactly head-on at 1 m/s each, 3 m apart, radii 0.25. Each agent's half-plane is the
    # other's reflected through the midpoint of their velocities: u_j = -u_i, so
    # point_i - v_i = -(point_j - v_j), and the directions are opposite. Both dodge to
    # their own right (the i agent drives +x and is sent to -y).
    p_i, v_i, p_j, v_j = np.array([-1.5, 0]), np.array([1.0, 0]), np.array([1.5, 0]), np.array([-1.0, 0])
    li = lines_of(p_i, v_i, 0.25, [p_j], [v_j], 0.25)
    lj = lines_of(p_j, v_j, 0.25, [p_i], [v_i], 0.25)
    np.testing.assert_allclose(li.points[0] - v_i, -(lj.points[0] - v_j), atol=1e-15)
    np.testing.assert_allclose(li.directions[0], -lj.directions[0], atol=1e-15)
    half_u = li.points[0] - v_i
    # |u| = |v_rel| sin(half-angle) = 2 * (0.5 / 3)
    assert np.linalg.norm(half_u) == pytest.approx(0.5 * 2.0 * (0.5 / 3.0), abs=1e-15)
    assert half_u[1] < 0 < (lj.points[0] - v_j)[1]


def test_random_pairs_get_mirror_image_half_planes():
    rng = np.random.default_rng(3)
    for _ in range(300):
        p_i, p_j = rng.uniform(-2, 2, (2, 2))
        v_i, v_j = rng.uniform(-1.5, 1.5, (2, 2))
        r_i, r_j = rng.uniform(0.1, 0.5, 2)
        li = lines_of(p_i, v_i, r_i, [p_j], [v_j], r_j)
        lj = lines_of(p_j, v_j, r_j, [p_i], [v_i], r_i)
        np.testing.assert_allclose(li.points[0] - v_i, -(lj.points[0] - v_j), atol=1e-12)
        np.testing.assert_allclose(li.directions[0], -lj.directions[0], atol=1e-12)


def test_reciprocal_choice_avoids_the_collision():
    """Both agents choosing their point (the smallest change) leaves the pair on the boundary
    of the velocity obstacle: no collision within the horizon."""
    p_i, v_i, p_j, v_j = np.array([0.0, 0]), np.array([1.0, 0.1]), np.array([2.0, 0]), np.array([-1.0, 0])
    li = lines_of(p_i, v_i, 0.25, [p_j], [v_j], 0.25)
    lj = lines_of(p_j, v_j, 0.25, [p_i], [v_i], 0.25)
    rel_v = li.points[0] - lj.points[0]
    times = np.linspace(0, TAU, 2001)
    gaps = np.linalg.norm((p_j - p_i)[None] - times[:, None] * rel_v[None], axis=1)
    assert gaps.min() >= 0.5 - 1e-9
    assert gaps.min() <= 0.5 + 1e-3  # and only just: u is the smallest change


def test_batched_lines_equal_one_agent_at_a_time():
    rng = np.random.default_rng(4)
    n, k = 20, 6
    pos, vel = rng.uniform(-3, 3, (n, 2)), rng.uniform(-1, 1, (n, 2))
    nbr_pos, nbr_vel = rng.uniform(-3, 3, (n, k, 2)), rng.uniform(-1, 1, (n, k, 2))
    radii, nbr_radii = rng.uniform(0.1, 0.6, n), rng.uniform(0.1, 0.6, (n, k))
    batch = orca_lines(pos, vel, radii, nbr_pos, nbr_vel, nbr_radii, TAU, DT)
    for i in range(n):
        one = orca_lines(pos[i], vel[i], radii[i], nbr_pos[i], nbr_vel[i], nbr_radii[i], TAU, DT)
        np.testing.assert_allclose(batch.points[i], one.points, rtol=0, atol=1e-15)
        np.testing.assert_allclose(batch.directions[i], one.directions, rtol=0, atol=1e-15)


# -- cross-check against RVO2 ----------------------------------------------------------------


def f32(x):
    """Round to float32 so that RVO2 (which stores float) sees exactly our inputs."""
    return np.asarray(x, dtype=np.float32).astype(float)


def classify(rel_pos, rel_vel, combined, tau, dt):
    """Which branch of RVO2's computeNewVelocity a neighbour takes (written out scalar)."""
    dist_sq = rel_pos @ rel_pos
    if dist_sq <= combined**2:
        return "collision"
    w = rel_vel - rel_pos / tau
    dot1 = w @ rel_pos
    if dot1 < 0 and dot1**2 > combined**2 * (w @ w):
        return "circle"
    return "left" if rel_pos[0] * w[1] - rel_pos[1] * w[0] > 0 else "right"


def random_configuration(rng):
    """One agent at the origin-ish and 1-5 neighbours, some overlapping, some far."""
    k = int(rng.integers(1, 6))
    radius = f32(rng.uniform(0.1, 0.5))
    position = f32(rng.uniform(-1, 1, 2))
    velocity = f32(rng.uniform(-1.5, 1.5, 2))
    angles = rng.uniform(-np.pi, np.pi, k)
    nbr_radii = f32(rng.uniform(0.1, 0.5, k))
    # Distances from 0.3x to ~8x the combined radius: collisions, near cones, far cut-offs.
    dists = (radius + nbr_radii) * rng.choice([0.5, 1.5, 3.0, 8.0], k) * rng.uniform(0.6, 1.4, k)
    nbr_pos = f32(position + dists[:, None] * np.column_stack([np.cos(angles), np.sin(angles)]))
    nbr_vel = f32(rng.uniform(-1.5, 1.5, (k, 2)))
    preferred = f32(rng.uniform(-1.5, 1.5, 2))
    max_speed = f32(rng.uniform(0.5, 2.0))
    return position, velocity, radius, nbr_pos, nbr_vel, nbr_radii, preferred, float(max_speed)


def run_rvo2(pyrvo, position, velocity, radius, nbr_pos, nbr_vel, nbr_radii, preferred, max_speed):
    """RVO2's lines of agent 0 (in its neighbour order) and its new velocity."""
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(DT)
    # neighborDist, maxNeighbors, timeHorizon, timeHorizonObst, radius, maxSpeed
    sim.set_agent_defaults(100.0, 20, TAU, TAU, float(radius), max_speed)
    sim.add_agent(tuple(position))
    for p in nbr_pos:
        sim.add_agent(tuple(p))
    sim.set_agent_velocity(0, tuple(velocity))
    sim.set_agent_pref_velocity(0, tuple(preferred))
    for j, (v, r) in enumerate(zip(nbr_vel, nbr_radii), start=1):
        sim.set_agent_velocity(j, tuple(v))
        sim.set_agent_radius(j, float(r))
        sim.set_agent_pref_velocity(j, tuple(v))
    sim.do_step()
    order, directions, points = [], [], []
    for line in range(sim.get_agent_num_orca_lines(0)):
        order.append(sim.get_agent_agent_neighbor(0, line) - 1)
        direction, point = sim.get_agent_orca_line(0, line)  # direction first
        directions.append(direction)
        points.append(point)
    return np.array(order), np.array(points), np.array(directions), np.array(sim.get_agent_velocity(0).to_tuple())


def test_lines_and_velocities_match_rvo2():
    pyrvo = pytest.importorskip("pyrvo")
    rng = np.random.default_rng(2024)
    branches = {"collision": 0, "circle": 0, "left": 0, "right": 0}
    outcomes = {"feasible": 0, "infeasible": 0}
    for case in range(300):
        position, velocity, radius, nbr_pos, nbr_vel, nbr_radii, preferred, max_speed = random_configuration(rng)
        order, rvo_points, rvo_dirs, rvo_velocity = run_rvo2(
            pyrvo, position, velocity, radius, nbr_pos, nbr_vel, nbr_radii, preferred, max_speed
        )
        assert sorted(order) == list(range(len(nbr_pos))), f"case {case}: RVO2 saw {order}"
        ours = lines_of(position, velocity, radius, nbr_pos[order], nbr_vel[order], nbr_radii[order])
        scale = 1.0 + np.abs(ours.points)  # collision-case points reach (r_i + r_j) / dt
        np.testing.assert_allclose(ours.points, rvo_points, rtol=0, atol=2e-5 * scale.max(),
                                   err_msg=f"case {case}")
        np.testing.assert_allclose(ours.directions, rvo_dirs, rtol=0, atol=2e-5, err_msg=f"case {case}")
        for j in order:
            branches[classify(nbr_pos[j] - position, velocity - nbr_vel[j], radius + nbr_radii[j], TAU, DT)] += 1

        chosen, feasible = solve_velocity(ours, preferred, max_speed)
        if feasible:
            outcomes["feasible"] += 1
            np.testing.assert_allclose(chosen, rvo_velocity, rtol=0, atol=2e-5 * scale.max(),
                                       err_msg=f"case {case}")
        else:
            # RVO2's float32 answer can sit slightly outside the speed circle; compare the
            # largest violation, which is what linearProgram3 minimises.
            outcomes["infeasible"] += 1
            ours_worst = -ours.slack(chosen).min()
            rvo_worst = -ours.slack(rvo_velocity).min()
            # Unit normals: RVO2's overshoot of the circle lowers its violation by at most as much.
            overshoot = max(0.0, np.linalg.norm(rvo_velocity) - max_speed)
            assert ours_worst <= rvo_worst + overshoot + 1e-5 * scale.max(), f"case {case}"
            assert ours_worst >= rvo_worst - 2e-5 * scale.max(), f"case {case}"
            assert np.linalg.norm(chosen) <= max_speed + 1e-9
            # Where two violations tie, the optimum slides along their bisector and float32 moves
            # it by up to 5e-3 m/s (measured). Nearly antiparallel lines put the bisector's point
            # hundreds of m/s out, and RVO2's float32 circle test then cancels catastrophically
            # (measured: 0.025 m/s outside the circle); there, only the violation is compared.
            if overshoot < 1e-3:
                np.testing.assert_allclose(chosen, rvo_velocity, atol=1e-2, err_msg=f"case {case}")
    for name, count in {**branches, **outcomes}.items():
        assert count >= 10, f"the random cases hit {name} only {count} times: {branches}, {outcomes}"
