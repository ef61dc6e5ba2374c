"""One agent's decision: the body of the paper's Algorithm 1, for every method.

``rl-orca`` (the paper):

1. each of the K nearest neighbours within sensing range gives one policy action
   (:mod:`rlorca.observation`, :mod:`rlorca.policy`); with nobody in range, the absent
   neighbour stands in;
2. the actions are combined with weights ``exp(-alpha D) / D`` (:mod:`rlorca.combine`);
3. each neighbour gives an ORCA half-plane on the next velocity (:mod:`rlorca.orca`), with
   the disc radius enlarged by ``safety_margin`` to absorb the linearisation error (paper
   Sec. IV-B, last paragraph); towards a standing neighbour the agent takes the whole of the
   avoidance, over a shorter horizon (docs/algorithm.md says why);
4. the half-planes are mapped into action space through ``v_{k+1} ~= A_v a + b_v``
   linearised at the combined action (:func:`rlorca.bicycle.velocity_jacobian`), and the QP
   of :mod:`rlorca.safety` picks the nearest safe action: nearest in a distance that counts
   steering ``steer_weight`` times acceleration (the paper's is plain; :class:`DecisionParams`
   says why and when).

``rl`` stops after step 2 (the ablation without constraints). ``orca`` skips the policy: it
takes the preferred velocity straight at the goal, solves ORCA's own velocity LP
(:mod:`rlorca.linear_program`) and tracks the result (:mod:`rlorca.tracking`).

An agent that has arrived brakes to a standstill with straight wheels and stays where it
stops; it still counts as a neighbour for the others. An ``rl-orca`` agent that is backing
off (:mod:`rlorca.recovery`) hands the QP full reverse as its target instead of step 2's
action; agents otherwise drive forward only.

:func:`decide_batch` decides for N agents at once with numpy (the in-process simulator);
:func:`decide` is one agent, as an agent process runs it, in plain floats per neighbour.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from rlorca import bicycle
from rlorca.bicycle import DT, BicycleParams, linearise_one
from rlorca.combine import (
    combination_weights,
    combination_weights_one,
    combine_actions,
    pseudo_distance,
    pseudo_distance_one,
)
from rlorca.linear_program import solve_velocity
from rlorca.neighbours import nearest_within
from rlorca.observation import absent_neighbour, observe
from rlorca.orca import Lines, orca_line, orca_lines
from rlorca.policy import Policy
from rlorca.recovery import back_off_target
from rlorca.safety import FEASIBILITY_TOL, Status, filter_action, filter_batch
from rlorca.tracking import track_velocity

try:  # the compiled twin of decide()'s float path (rlorca/_kernel.c), built on install
    from rlorca import _kernel
except ImportError:  # a source tree run without building it: the float path does it all
    _kernel = None


class Method(str, enum.Enum):
    RL_ORCA = "rl-orca"  #: policy, combination and ORCA-constrained QP (the paper)
    RL = "rl"  #: policy and combination, no constraints
    ORCA = "orca"  #: ORCA velocity LP on a goal-directed preferred velocity, then tracking

    @classmethod
    def parse(cls, value: "str | Method") -> "Method":
        try:
            return cls(value)
        except ValueError:
            names = ", ".join(m.value for m in cls)
            raise ValueError(f"unknown method {value!r}; choose one of {names}") from None


@dataclass(frozen=True)
class DecisionParams:
    """How an agent perceives its neighbours and reacts to them."""

    sensing_range: float = 5.0
    """[m] neighbours farther than this are not seen. At least (v_i + v_j) * time_horizon
    plus both radii, so that nobody who could collide within the horizon is missed."""
    max_neighbours: int = 10
    """K, how many of the nearest neighbours in range are considered."""
    time_horizon: float = 2.0
    """[s] ORCA's tau: collisions within this window are avoided."""
    standing_time_horizon: float = 0.5
    """[s] tau against neighbours slower than ``standing_speed`` (parked, waiting): like
    RVO2's separate horizon for static obstacles, shorter lets an agent pass close by."""
    standing_speed: float = 0.05
    """[m/s] below this a neighbour counts as standing."""
    standing_responsibility: float = 1.0
    """Share of the avoidance an agent takes towards a standing neighbour: all of it, not
    ORCA's reciprocal half (0.5), since one parked at its goal never moves out of the way."""
    safety_margin: float = 0.03
    """[m] added to every radius in the ORCA half-planes (paper: "slightly enlarging r")."""
    alpha: float = 1.0
    """[1/m] decay of the combination weights exp(-alpha D) / D."""
    beta: float = 0.5
    """[s/m] velocity scaling of the pseudo-distance, gamma = exp(-beta |v_j|)."""
    goal_gain: float = 1.0
    """[1/s] ``orca``'s preferred speed is min(max_speed, goal_gain * distance to goal)."""
    park_decel: float = 1.0
    """[m/s^2] how hard an agent that has arrived brakes to a stop (capped by max_accel).
    ORCA assumes a neighbour keeps its velocity; one that stops dead in front of a close
    follower breaks that promise faster than the follower can answer, while one that coasts
    on runs into those already parked."""
    approach_decel: float = 1.0
    """[m/s^2] near its goal an agent drives no faster than it could stop from there at this
    deceleration, sqrt(2 approach_decel d) at distance d (the action box enforces it), so it
    arrives slowly and parks without braking hard in front of whoever follows it; 0: no
    limit (the agent reaches its goal at full speed and then brakes at ``park_decel``)."""
    reverse_speed: float = 0.3
    """[m/s] how fast an agent backing off (:mod:`rlorca.recovery`) may reverse; the robot's
    ``BicycleParams.min_speed`` caps it. Otherwise agents drive forward only."""
    steer_weight: float = 8.0
    """How much rather the safety QP gives up speed than steering: its distance counts a
    unit of normalised steering this many times a unit of normalised acceleration
    (:mod:`rlorca.safety`). With the paper's plain distance (1), two agents driving side by
    side, the goal of one on the other's side, drive on together past that goal: the QP
    straightens the one that wants to turn, at full speed, for as long as the other is
    there. Weighted, it brakes, lets the other pass and turns in behind it. Not while
    backing off, nor with a standing neighbour (slower than ``standing_speed``) within
    ``steer_weight_range``: one that waits or has parked never passes, and braking in front
    of it only stalls; there the plain distance steers round it."""
    steer_weight_range: float = 1.0
    """[m] centre distance within which a standing neighbour turns ``steer_weight`` off."""

    def __post_init__(self) -> None:
        for name in ("sensing_range", "time_horizon", "standing_time_horizon", "goal_gain", "reverse_speed",
                     "park_decel"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DecisionParams.{name} must be positive, got {getattr(self, name)!r}")
        for name in ("safety_margin", "alpha", "beta", "standing_speed", "approach_decel", "steer_weight_range"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"DecisionParams.{name} must be >= 0, got {getattr(self, name)!r}")
        if not (self.steer_weight > 0 and math.isfinite(self.steer_weight)):
            raise ValueError(f"DecisionParams.steer_weight must be positive and finite, got {self.steer_weight!r}")
        if not 0.0 < self.standing_responsibility <= 1.0:
            raise ValueError(f"DecisionParams.standing_responsibility must be in (0, 1], got {self.standing_responsibility!r}")
        if int(self.max_neighbours) != self.max_neighbours or self.max_neighbours < 1:
            raise ValueError(f"DecisionParams.max_neighbours must be a positive integer, got {self.max_neighbours!r}")


class DecisionBatch(NamedTuple):
    """Decisions of N agents; K is the neighbour slot count."""

    actions: np.ndarray  #: (N, 2) physical action [rad, m/s^2] to apply
    combined: np.ndarray  #: (N, 2) physical action before the safety layer
    status: np.ndarray  #: (N,) :class:`rlorca.safety.Status` codes
    violation: np.ndarray  #: (N,) [m/s] largest violation of the linearised constraints
    lines: Lines  #: (N, K, 2) ORCA half-planes in velocity space (``orca`` and ``rl-orca``)
    line_mask: np.ndarray  #: (N, K) which half-planes are real
    backing: np.ndarray  #: (N,) bool, the agent was backing off (its target was reverse)


class Decision(NamedTuple):
    """One agent's decision."""

    action: np.ndarray  #: (2,) physical action [rad, m/s^2]
    combined: np.ndarray  #: (2,) physical action before the safety layer
    status: Status
    violation: float  #: [m/s]
    lines: Lines  #: (K, 2) the half-planes that were applied
    neighbours: np.ndarray  #: (K,) indices into the observed neighbours, nearest first
    backing: bool = False  #: the agent was backing off (its target was reverse)


def _distance(x: float, y: float, gx: float, gy: float) -> float:
    return math.sqrt((gx - x) * (gx - x) + (gy - y) * (gy - y))


def approach_speed(distance: float, bike: BicycleParams, params: "DecisionParams") -> float:
    """[m/s] the top speed of an agent ``distance`` [m] from its goal: ``max_speed``, or
    less near the goal (``DecisionParams.approach_decel``)."""
    if params.approach_decel <= 0.0:
        return bike.max_speed
    return min(bike.max_speed, math.sqrt(2.0 * params.approach_decel * distance))


def qp_steer_weight(x: float, y: float, nbr_p, nbr_v, backing: bool, params: "DecisionParams") -> float:
    """The QP's ``steer_weight`` for one agent at ``(x, y)`` with its K chosen neighbours
    ``nbr_p, nbr_v`` (sequences of pairs): ``params.steer_weight``, or 1 while it backs off
    or with a standing neighbour within ``params.steer_weight_range``."""
    if backing or params.steer_weight == 1.0:
        return 1.0
    reach_sq, standing_sq = params.steer_weight_range ** 2, params.standing_speed ** 2
    for (qx, qy), (qvx, qvy) in zip(nbr_p, nbr_v):
        if qvx * qvx + qvy * qvy < standing_sq and (qx - x) * (qx - x) + (qy - y) * (qy - y) < reach_sq:
            return 1.0
    return float(params.steer_weight)


def qp_steer_weights(positions: np.ndarray, nbr_positions: np.ndarray, standing: np.ndarray, nbr_mask: np.ndarray,
                     backing: np.ndarray, params: "DecisionParams") -> np.ndarray:
    """:func:`qp_steer_weight` for N agents at ``positions (N, 2)``: neighbours
    ``nbr_positions (N, K, 2)``, which of them stand ``standing (N, K)``, which are real
    ``nbr_mask (N, K)``. Returns ``(N,)``."""
    off = nbr_positions - positions[:, None, :]
    near = np.einsum("nki,nki->nk", off, off) < params.steer_weight_range ** 2
    plain = backing | np.any(near & standing & nbr_mask, axis=1)
    return np.where(plain, 1.0, float(params.steer_weight))


def approach_speeds(distances: np.ndarray, bike: BicycleParams, params: "DecisionParams") -> np.ndarray:
    """:func:`approach_speed` for ``distances (N,)`` at once."""
    if params.approach_decel <= 0.0:
        return np.full(np.shape(distances), bike.max_speed)
    return np.minimum(bike.max_speed, np.sqrt(2.0 * params.approach_decel * np.asarray(distances, dtype=float)))


def _normalised_box(states, bike: BicycleParams, dt: float, floor=0.0, top_speed=None):
    """Bounds ``(lo, hi) (N, 2)`` on the normalised action; the acceleration part keeps the
    speed inside [floor, top_speed] over the next step (floor 0: forward only; top_speed
    ``(N,)``, default max_speed)."""
    a_lo, a_hi = bicycle.accel_bounds(states, bike, dt, floor, top_speed)
    ones = np.ones_like(a_lo)
    lo = np.stack([-ones, a_lo / bike.max_accel], axis=-1)
    hi = np.stack([ones, a_hi / bike.max_accel], axis=-1)
    return lo, hi


def _policy_actions(states, velocities, goals, nbr_pos, nbr_vel, nbr_mask, policy, params):
    """Combined normalised action (N, 2) of the policy over each agent's neighbours."""
    lonely = ~np.any(nbr_mask, axis=-1)
    if np.any(lonely):
        ghost_pos, ghost_vel = absent_neighbour(states, params.sensing_range)
        nbr_pos = nbr_pos.copy()
        nbr_vel = nbr_vel.copy()
        nbr_mask = nbr_mask.copy()
        nbr_pos[lonely, 0] = ghost_pos[lonely]
        nbr_vel[lonely, 0] = ghost_vel[lonely]
        nbr_mask[lonely, 0] = True
    obs = observe(states, velocities, goals, nbr_pos, nbr_vel)
    per_nbr = policy(obs)
    dist = pseudo_distance(states[:, None, :2] - nbr_pos, nbr_vel, params.beta)
    weights = combination_weights(dist, params.alpha, nbr_mask)
    return combine_actions(per_nbr, weights)


def decide_batch(
    states: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    nbr_positions: np.ndarray,
    nbr_velocities: np.ndarray,
    nbr_mask: np.ndarray,
    arrived: np.ndarray | None = None,
    backing: np.ndarray | None = None,
    *,
    policy: Policy | None,
    method: Method | str = Method.RL_ORCA,
    bike: BicycleParams = BicycleParams(),
    params: DecisionParams = DecisionParams(),
    dt: float = DT,
) -> DecisionBatch:
    """Decide for N agents from one frozen snapshot.

    ``states (N, 4)``, ``velocities (N, 2)`` (mean over the last step), ``goals (N, 2)``;
    neighbour slots ``nbr_positions, nbr_velocities (N, K, 2)`` with ``nbr_mask (N, K)``
    telling which slots hold a neighbour; ``arrived (N,)`` agents brake; ``backing (N,)``
    agents back off (:mod:`rlorca.recovery`; ``rl-orca`` only). ``policy`` may be None for
    ``orca``.
    """
    method = Method.parse(method)
    states = np.asarray(states, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    goals = np.asarray(goals, dtype=float)
    nbr_positions = np.asarray(nbr_positions, dtype=float)
    nbr_velocities = np.asarray(nbr_velocities, dtype=float)
    nbr_mask = np.asarray(nbr_mask, dtype=bool)
    n = states.shape[0]
    arrived = np.zeros(n, dtype=bool) if arrived is None else np.asarray(arrived, dtype=bool)
    backing = np.zeros(n, dtype=bool) if backing is None else np.asarray(backing, dtype=bool)
    backing = backing & ~arrived if method is Method.RL_ORCA else np.zeros(n, dtype=bool)
    scale = bike.action_scale
    reverse = min(params.reverse_speed, -bike.min_speed)
    to_goal = goals - states[:, :2]
    goal_dist = np.sqrt(to_goal[:, 0] * to_goal[:, 0] + to_goal[:, 1] * to_goal[:, 1])
    # An agent that has arrived parks at park_decel: no approach limit on its box.
    top = np.where(arrived, bike.max_speed, approach_speeds(goal_dist, bike, params))
    lo, hi = _normalised_box(states, bike, dt, np.where(backing, -reverse, 0.0), top)
    status = np.full(n, Status.FREE, dtype=np.int8)
    violation = np.zeros(n)

    radius = bike.radius + params.safety_margin
    if method is Method.RL:
        lines = Lines(np.zeros(nbr_positions.shape), np.zeros(nbr_positions.shape))
        line_mask = np.zeros(nbr_mask.shape, dtype=bool)
    else:
        standing = np.einsum("nki,nki->nk", nbr_velocities, nbr_velocities) < params.standing_speed**2
        horizon = np.where(standing, params.standing_time_horizon, params.time_horizon)
        lines = orca_lines(
            states[:, :2], velocities, radius, nbr_positions, nbr_velocities, radius, horizon, dt,
            np.where(standing, params.standing_responsibility, 0.5),
        )
        line_mask = nbr_mask

    if method is Method.ORCA:
        dist = goal_dist
        pref_speed = np.minimum(bike.max_speed, params.goal_gain * dist)
        preferred = to_goal * (pref_speed / np.maximum(dist, 1e-12))[:, None]
        combined_phys = track_velocity(states, preferred, bike, dt)
        chosen = preferred.copy()
        for i in np.flatnonzero(~arrived):
            sub = Lines(lines.points[i][line_mask[i]], lines.directions[i][line_mask[i]])
            if len(sub.points) == 0 or np.all(sub.slack(preferred[i]) >= -FEASIBILITY_TOL):
                continue
            chosen[i], feasible = solve_velocity(sub, preferred[i], bike.max_speed)
            status[i] = Status.SOLVED if feasible else Status.RELAXED
            violation[i] = max(0.0, float(-np.min(sub.slack(chosen[i]))))
        actions_phys = track_velocity(states, chosen, bike, dt)
    else:
        combined = _policy_actions(
            states, velocities, goals, nbr_positions, nbr_velocities, nbr_mask, policy, params
        )
        combined_phys = combined * scale
        if np.any(backing):  # the QP starts from full reverse instead of the policy's action
            combined = np.where(backing[:, None], back_off_target(states[:, 2], goals - states[:, :2]), combined)
        start = np.clip(combined, lo, hi)
        actions = start.copy()
        if method is Method.RL:
            status[:] = Status.UNFILTERED
        else:
            jac, offset = bicycle.velocity_jacobian(states, start * scale, bike, dt)
            jac_u = jac * scale  # columns per unit of normalised action
            offset_u = offset  # the linear model is exact at `start`, so b_v carries over
            normals = lines.normals
            G = np.einsum("nki,nij->nkj", normals, jac_u)
            h = np.einsum("nki,nki->nk", normals, lines.points) - np.einsum("nki,ni->nk", normals, offset_u)
            slack = np.einsum("nkj,nj->nk", G, start) - h
            unsafe = np.flatnonzero(np.any((slack < -FEASIBILITY_TOL) & line_mask, axis=-1) & ~arrived)
            if len(unsafe):
                weight = qp_steer_weights(states[unsafe, :2], nbr_positions[unsafe], standing[unsafe],
                                          nbr_mask[unsafe], backing[unsafe], params)
                actions[unsafe], status[unsafe], violation[unsafe] = filter_batch(
                    combined[unsafe], G[unsafe], h[unsafe], line_mask[unsafe], lo[unsafe], hi[unsafe], weight
                )
        actions_phys = actions * scale

    if np.any(arrived):
        # Brake towards speed 0 (from either side when the robot can reverse).
        stop = np.clip(np.clip(-states[:, 3] / dt, -params.park_decel, params.park_decel),
                       lo[:, 1] * bike.max_accel, hi[:, 1] * bike.max_accel)
        brake = np.stack([np.zeros(n), stop], axis=-1)
        actions_phys = np.where(arrived[:, None], brake, actions_phys)
        combined_phys = np.where(arrived[:, None], brake, combined_phys)
        status = np.where(arrived, np.int8(Status.ARRIVED), status)
        violation = np.where(arrived, 0.0, violation)
    return DecisionBatch(actions_phys, combined_phys, status, violation, lines, line_mask, backing)


def decide(
    state: np.ndarray,
    velocity: np.ndarray,
    goal: np.ndarray,
    nbr_positions: np.ndarray,
    nbr_velocities: np.ndarray,
    arrived: bool = False,
    backing: bool = False,
    *,
    policy: Policy | None,
    method: Method | str = Method.RL_ORCA,
    bike: BicycleParams = BicycleParams(),
    params: DecisionParams = DecisionParams(),
    dt: float = DT,
) -> Decision:
    """One agent's decision from its own ``state (4,)``, ``velocity (2,)``, ``goal (2,)`` and
    every neighbour it observed, ``nbr_positions, nbr_velocities (M, 2)`` in any order and
    range: the K nearest within sensing range are selected here.

    The same decision as :func:`decide_batch` for one agent, computed with plain floats per
    neighbour (an agent process runs this every tick, and numpy's per-call cost on arrays of
    ten entries would dominate); a test holds the two to the same answers.
    """
    method = Method.parse(method)
    if _kernel is not None and method is not Method.ORCA and not arrived and policy is not None:
        return _decide_compiled(state, velocity, goal, nbr_positions, nbr_velocities, backing,
                                policy=policy, method=method, bike=bike, params=params, dt=dt)
    x, y, psi, speed = (float(c) for c in state)
    vx, vy = float(velocity[0]), float(velocity[1])
    gx, gy = float(goal[0]), float(goal[1])
    nbr_positions = np.asarray(nbr_positions, dtype=float).reshape(-1, 2)
    nbr_velocities = np.asarray(nbr_velocities, dtype=float).reshape(-1, 2)
    chosen = nearest_within((x, y), nbr_positions, params.max_neighbours, params.sensing_range)
    nbr_p = nbr_positions[chosen].tolist()
    nbr_v = nbr_velocities[chosen].tolist()
    scale_d, scale_a = bike.max_steer, bike.max_accel
    backing = bool(backing) and not arrived and method is Method.RL_ORCA
    floor = -min(params.reverse_speed, -bike.min_speed) if backing else 0.0
    # bicycle.accel_bounds, in floats: keep the speed in [floor, top] over the step.
    speed_c = min(max(speed, bike.min_speed), bike.max_speed)
    a_lo = min(max((floor - speed_c) / dt, -bike.max_accel), bike.max_accel)
    # An agent that has arrived parks at park_decel: no approach limit on its box.
    top = bike.max_speed if arrived else approach_speed(_distance(x, y, gx, gy), bike, params)
    a_hi = max(min(bike.max_accel, (top - speed_c) / dt), a_lo)
    lo = (-1.0, a_lo / scale_a)
    hi = (1.0, a_hi / scale_a)
    radius = bike.radius + params.safety_margin
    standing_tau, standing_sq = params.standing_time_horizon, params.standing_speed**2
    standing_share = params.standing_responsibility
    lines = [] if method is Method.RL else [
        orca_line(x, y, vx, vy, radius, qx, qy, qvx, qvy, radius, standing_tau, dt, standing_share)
        if qvx * qvx + qvy * qvy < standing_sq else
        orca_line(x, y, vx, vy, radius, qx, qy, qvx, qvy, radius, params.time_horizon, dt, 0.5)
        for (qx, qy), (qvx, qvy) in zip(nbr_p, nbr_v)
    ]
    table = np.array(lines).reshape(-1, 4)
    line_arrays = Lines(table[:, :2], table[:, 2:])

    if arrived:
        stop = min(max(-speed_c / dt, -params.park_decel), params.park_decel)  # brake towards 0
        action = np.array([0.0, min(max(stop, a_lo), a_hi)])
        return Decision(action, action.copy(), Status.ARRIVED, 0.0, line_arrays, chosen)

    if method is Method.ORCA:
        dx, dy = gx - x, gy - y
        dist = math.hypot(dx, dy)
        pref_speed = min(bike.max_speed, params.goal_gain * dist)
        k = pref_speed / max(dist, 1e-12)
        preferred = np.array([dx * k, dy * k])
        status, violation, chosen_v = Status.FREE, 0.0, preferred
        if lines and np.any(line_arrays.slack(preferred) < -FEASIBILITY_TOL):
            chosen_v, feasible = solve_velocity(line_arrays, preferred, bike.max_speed)
            status = Status.SOLVED if feasible else Status.RELAXED
            violation = max(0.0, float(-np.min(line_arrays.slack(chosen_v))))
        st = np.asarray(state, dtype=float)
        combined = track_velocity(st, preferred, bike, dt)
        action = track_velocity(st, chosen_v, bike, dt)
        return Decision(action, combined, status, violation, line_arrays, chosen)

    seen_p, seen_v = nbr_p, nbr_v  # the chosen neighbours, before the absent one stands in
    # Policy action per neighbour, in the agent's frame (rlorca.observation's table).
    c, s = math.cos(psi), math.sin(psi)
    if not nbr_p:  # the absent neighbour of rlorca.observation: at rest, straight behind
        reach = params.sensing_range
        nbr_p, nbr_v = [[x - reach * c, y - reach * s]], [[0.0, 0.0]]
    # Network inputs: the observation table of rlorca.observation, through Policy.preprocess
    # (goal shortened to goal_clip, every entry divided by obs_scale) in plain floats.
    gdx, gdy = gx - x, gy - y
    k0, k1, k2, k3, k4, k5, k6, k7 = policy.inv_scale.tolist()
    shrink = policy.goal_shrink(math.hypot(gdx, gdy))
    own = [(c * gdx + s * gdy) * shrink * k0, (-s * gdx + c * gdy) * shrink * k1,
           (c * vx + s * vy) * k2, (-s * vx + c * vy) * k3]
    rows, dists = [], []
    for (qx, qy), (qvx, qvy) in zip(nbr_p, nbr_v):
        rx, ry = qx - x, qy - y
        rows.append(own + [(c * rx + s * ry) * k4, (-s * rx + c * ry) * k5,
                           (c * qvx + s * qvy) * k6, (-s * qvx + c * qvy) * k7])
        dists.append(pseudo_distance_one(-rx, -ry, qvx, qvy, params.beta))
    per_nbr = policy.network(np.array(rows)).tolist()
    u_d = u_a = 0.0
    for w, (a_d, a_a) in zip(combination_weights_one(dists, params.alpha), per_nbr):
        u_d += w * a_d
        u_a += w * a_a
    combined = np.array([u_d * scale_d, u_a * scale_a])
    if backing:  # rlorca.recovery.back_off_target: full reverse, steering against the goal side
        side = -s * gdx + c * gdy
        u_d, u_a = (-1.0 if side > 0.0 else 1.0), -1.0
    aim = (u_d, u_a)  # the QP's target: the combined action itself, not clipped
    u_d = min(max(u_d, lo[0]), hi[0])
    u_a = min(max(u_a, lo[1]), hi[1])
    if method is Method.RL:
        action = np.array([u_d * scale_d, u_a * scale_a])
        return Decision(action, combined, Status.UNFILTERED, 0.0, line_arrays, chosen)

    # Half-planes n.(A u + b) >= n.p in the normalised action u (paper eq. (cons)).
    (a11, a12, a21, a22), (b1, b2) = linearise_one(psi, speed, u_d * scale_d, u_a * scale_a, bike, dt)
    a11, a21, a12, a22 = a11 * scale_d, a21 * scale_d, a12 * scale_a, a22 * scale_a
    G, h, unsafe = [], [], False
    for px_, py_, dx_, dy_ in lines:
        nx, ny = -dy_, dx_
        g1, g2 = nx * a11 + ny * a21, nx * a12 + ny * a22
        hh = nx * (px_ - b1) + ny * (py_ - b2)
        G.append((g1, g2))
        h.append(hh)
        if g1 * u_d + g2 * u_a - hh < -FEASIBILITY_TOL:
            unsafe = True
    if not unsafe:
        action = np.array([u_d * scale_d, u_a * scale_a])
        return Decision(action, combined, Status.FREE, 0.0, line_arrays, chosen, backing)
    result = filter_action(aim, G, h, lo, hi, qp_steer_weight(x, y, seen_p, seen_v, backing, params))
    action = result.action * bike.action_scale
    return Decision(action, combined, result.status, result.violation, line_arrays, chosen, backing)


_HEADER = 16  # rlorca/_kernel.c's out[] layout: 16 scalars, then lines (4K), G (2K), h (K)
_O_WEIGHT = 12  # out[] slot of the QP's steer weight (O_WEIGHT there), set when the QP ran


def _decide_compiled(state, velocity, goal, nbr_positions, nbr_velocities, backing, *,
                     policy: Policy, method: Method, bike: BicycleParams, params: DecisionParams,
                     dt: float) -> Decision:
    """:func:`decide` for ``rl-orca`` and ``rl`` in C up to and including a feasible QP
    (rlorca/_kernel.c mirrors the float path; a test holds them together); infeasible
    constraints go to :func:`rlorca.safety.filter_action`'s soft QP (piqp)."""
    backing = bool(backing) and method is Method.RL_ORCA
    floor = -min(params.reverse_speed, -bike.min_speed) if backing else 0.0
    k_max = int(params.max_neighbours)
    prm = np.array([
        k_max, params.sensing_range, bike.radius + params.safety_margin, params.time_horizon,
        params.standing_time_horizon, params.standing_speed, params.standing_responsibility,
        params.alpha, params.beta, policy.goal_clip, bike.l_f, bike.l_r, bike.max_speed,
        bike.min_speed, bike.max_steer, bike.max_accel, dt, floor,
        1.0 if method is Method.RL else 0.0, 1.0 if backing else 0.0,
        approach_speed(_distance(float(state[0]), float(state[1]), float(goal[0]), float(goal[1])), bike, params),
        params.steer_weight, params.steer_weight_range,
    ])
    out = np.empty(_HEADER + 7 * k_max)
    chosen = np.empty(k_max, dtype=np.int64)
    k = _kernel.decide_core(
        np.ascontiguousarray(state, dtype=float), np.ascontiguousarray(velocity, dtype=float),
        np.ascontiguousarray(goal, dtype=float),
        np.ascontiguousarray(nbr_positions, dtype=float).reshape(-1), 
        np.ascontiguousarray(nbr_velocities, dtype=float).reshape(-1),
        prm, policy._widths, policy._theta, policy.inv_scale, out, chosen,
    )
    chosen = chosen[:k]
    scale_d, scale_a = bike.max_steer, bike.max_accel
    table = out[_HEADER : _HEADER + 4 * k].reshape(k, 4) if method is Method.RL_ORCA else np.zeros((0, 4))
    lines = Lines(table[:, :2].copy(), table[:, 2:].copy())
    combined = np.array([out[0] * scale_d, out[1] * scale_a])
    u_d, u_a = out[4], out[5]
    if method is Method.RL:
        return Decision(np.array([u_d * scale_d, u_a * scale_a]), combined, Status.UNFILTERED, 0.0, lines, chosen)
    if out[8] == 0.0:
        return Decision(np.array([u_d * scale_d, u_a * scale_a]), combined, Status.FREE, 0.0, lines, chosen, backing)
    if out[9] == 1.0:  # the kernel's exact QP: feasible, nearest safe action
        return Decision(np.array([out[10] * scale_d, out[11] * scale_a]), combined, Status.SOLVED, 0.0, lines,
                        chosen, backing)
    g_at = _HEADER + 4 * k_max
    h_at = g_at + 2 * k_max
    result = filter_action((out[2], out[3]), out[g_at : g_at + 2 * k].reshape(k, 2), out[h_at : h_at + k],
                           (-1.0, out[6]), (1.0, out[7]), out[_O_WEIGHT])
    return Decision(result.action * bike.action_scale, combined, result.status, result.violation, lines, chosen,
                    backing)
