"""One agent's decision: the body of the paper's Algorithm 1, for every method.

``rl-orca`` (the paper), in the named steps of :func:`decide_batch`:

1. the K nearest neighbours within sensing range (:mod:`rlorca.neighbours`);
2. the action box: full steering, forward only (reverse while backing off), no faster near
   the goal than the agent could stop from there (:func:`action_box`);
3. each neighbour gives an ORCA half-plane on the next velocity (:mod:`rlorca.orca`), with
   the disc radius enlarged by ``safety_margin`` to absorb the linearisation error (paper
   Sec. IV-B, last paragraph); towards a standing neighbour the agent takes the whole of the
   avoidance, over a shorter horizon (docs/algorithm.md says why) (:func:`orca_constraints`);
4. each neighbour gives one policy action (:mod:`rlorca.observation`, :mod:`rlorca.policy`),
   combined with weights ``exp(-alpha D) / D`` (:mod:`rlorca.combine`); with nobody in
   range, the absent neighbour stands in (:func:`policy_action`);
5. the half-planes are mapped into action space through ``v_{k+1} ~= A_v a + b_v``
   linearised at the combined action (the robot model's velocity Jacobian,
   :mod:`rlorca.dynamics`) (:func:`action_rows`), and the QP of :mod:`rlorca.safety` picks
   the nearest safe action: nearest in a distance that counts steering ``steer_weight``
   times acceleration (the paper's is plain; :class:`DecisionParams` says why and when)
   (:func:`safe_action`); where none is safe, the least largest violation of the
   neighbours' half-planes with the static obstacles' kept whole (RVO2's choice,
   :func:`rlorca.safety.kept_whole`; with ``no_worse_than_braking``, only among the actions
   no worse than braking hard for any neighbour, :func:`brake_action`).

``rl`` stops after step 4 (the ablation without constraints). ``orca`` skips the policy: it
takes the preferred velocity straight at the goal, solves ORCA's own velocity LP
(:mod:`rlorca.linear_program`) and tracks the result (:func:`orca_action`).

An agent that has arrived brakes to a standstill with straight wheels and stays where it
stops (:func:`park`); it still counts as a neighbour for the others. Its brake keeps the
promise a driving agent's guard made: an ``rl-orca`` agent's park brake goes through the
stopping guard like any action, so it brakes at ``max_accel`` instead of ``park_decel`` where
its soft stop would not fit in the free way to a neighbour ahead. An ``rl-orca`` agent
that is backing off (:mod:`rlorca.recovery`) hands the QP full reverse as its target instead
of step 4's action; agents otherwise drive forward only.

Two implementations, one decision. :func:`decide_batch` is the reference, numpy over N
agents' neighbour slots, written to be read. ``rlorca/_kernel.c`` is the same steps
compiled, agent by agent (one agent decided alone gets the same bits as among ten
thousand); a test holds it to the reference on randomised crowds and parameters. The entry
points use it wherever it is built, and the reference otherwise (saying so once on
stderr): :func:`decide_crowd` for N agents that see each other (the in-process simulator,
``swarm eval``), :func:`decide` for one agent and what it observed (an agent process).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import math
import sys
from dataclasses import dataclass
from typing import Mapping, NamedTuple

import numpy as np

from rlorca.combine import combination_weights, combine_actions, pseudo_distance
from rlorca.dynamics import HEADING, MODELS, POSITION, RobotModel
from rlorca.dynamics.bicycle import DT, BicycleParams
from rlorca.dynamics.fleet import Fleet
from rlorca.linear_program import solve_velocity
from rlorca.neighbours import nearest_within, neighbour_table
from rlorca.observation import absent_neighbour, observe
from rlorca.obstacles import ObstacleMap, default_obstacle_range, obstacle_lines
from rlorca.orca import Lines, orca_lines
from rlorca.policy import Policy
from rlorca.recovery import back_off_target
from rlorca.safety import FEASIBILITY_TOL, Status, filter_batch

try:  # the compiled decision (rlorca/_kernel.c), built on install
    from rlorca import _kernel
except ImportError:  # a source tree run without building it: the reference decides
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
    time_horizon_obst: float = 2.0
    """[s] RVO2's timeHorizonObst: collisions with static obstacles within this window are
    avoided (:mod:`rlorca.obstacles`); edges farther than ``time_horizon_obst * max_speed``
    plus the radius are not considered."""
    obstacle_push: float = 10.0
    """[1/s] an agent closer to an obstacle than its radius plus ``safety_margin`` must move
    away at least this times how far inside it is (RVO2: 0, only not closer). The
    linearised decision lets an agent pressed against a wall by its neighbours creep in by
    up to a millimetre a tick; with RVO2's 0, it crept through the 0.03 m margin into
    contact (crossing and doorway: 20 and 4 contacts), with 10 none did."""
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
    on runs into those already parked. With ``stopping_guard`` (``rl-orca``), an arrived agent
    whose stop at this rate would not fit in the free way to a neighbour ahead brakes at
    ``max_accel`` instead: the guard that let it drive there assumed it could."""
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
    nudge: float = 0.1
    """Amplitude, in the normalised turning command (steering for the bicycle), of the
    perturbation that breaks symmetry (:mod:`rlorca.nudge`): each agent adds this times its
    own number in [-1, 1), a pure function of the run's seed, its id and the tick, to its
    combined turning command before the safety filter. An exactly symmetric crowd otherwise
    stays symmetric under a rule every agent shares, and deadlocks as one (a ring of agents
    all braking together); 0: none. Chosen on the density sweep's tuning set (0.05, 0.1,
    0.3: docs/density.md)."""
    no_worse_than_braking: bool = False
    """Where the half-planes leave no room (status relaxed), choose the least largest
    violation only among the actions that violate no half-plane more than braking hard does
    (:func:`brake_action`, :mod:`rlorca.safety`): a stated guarantee against braking for every
    neighbour and obstacle edge. False: RVO2's plain least largest violation. Off by default
    on the held-out evidence (docs/density.md, "Safety"): on the density sweep's tuning set it
    took the contacts from 82 to 3 (all of the flowers' at 2.5 diameters gone) but 87 agents
    fewer home; on the held-out report set all 56 of the flowers' contacts went, but the
    random crowds got 14 in 12 runs (1 in 1 before), and 144 agents fewer got home (48 clean
    runs of 149 against 66)."""
    stopping_guard: bool = True
    """After the safety filter, an agent brakes (:func:`stopping_guard_actions`) where its
    stopping path (the step at the chosen action's mean velocity, then braking at
    ``max_accel``) and the farthest a neighbour ahead on that line could come towards it (a
    step at ``max_accel`` from its present speed, then braking) would not both fit in the free
    way between their discs grown by ``safety_margin`` (:func:`stopping_path_blocked`): a
    guarantee over the stopping distance, not one step, that does not rest on the half-planes
    being feasible. On the density sweep (docs/density.md, "Safety"): no contact on the tuning
    set (25 before) for 45 agents fewer home, and none on the held-out set (33 before) for 97
    fewer, braking outright; the results table stays clean."""
    stopping_blend: bool = True
    """Where ``stopping_guard`` finds the filter's action blocked, take the action the largest
    fraction of the way from braking to it whose stopping path still fits
    (:func:`stopping_guard_actions`) rather than braking outright: the same guarantee, and no
    more braking than it needs. On the density sweep (docs/density.md, "The least braking"):
    still no contact, 5, 27 and 11 agents more home (tuning, report, fresh); the results
    table's flower of 24 home at 9.4 s (25.1 braking outright)."""
    stopping_keep_turning: bool = True
    """With ``stopping_blend``, brake in the acceleration alone, keeping the filter's turning
    command, wherever braking fully under it passes the rule (elsewhere, and without this,
    the fraction is taken on the way from the brake itself, straight wheels)."""

    def __post_init__(self) -> None:
        for name in ("sensing_range", "time_horizon", "standing_time_horizon", "time_horizon_obst", "goal_gain",
                     "reverse_speed", "park_decel"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DecisionParams.{name} must be positive, got {getattr(self, name)!r}")
        for name in ("safety_margin", "alpha", "beta", "standing_speed", "approach_decel", "steer_weight_range",
                     "obstacle_push", "nudge"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"DecisionParams.{name} must be >= 0, got {getattr(self, name)!r}")
        if not (self.nudge <= 1.0 and math.isfinite(self.nudge)):
            raise ValueError(f"DecisionParams.nudge must be in [0, 1], got {self.nudge!r}")
        if not (self.steer_weight > 0 and math.isfinite(self.steer_weight)):
            raise ValueError(f"DecisionParams.steer_weight must be positive and finite, got {self.steer_weight!r}")
        if not 0.0 < self.standing_responsibility <= 1.0:
            raise ValueError(f"DecisionParams.standing_responsibility must be in (0, 1], got {self.standing_responsibility!r}")
        if int(self.max_neighbours) != self.max_neighbours or self.max_neighbours < 1:
            raise ValueError(f"DecisionParams.max_neighbours must be a positive integer, got {self.max_neighbours!r}")


class DecisionBatch(NamedTuple):
    """Decisions of N agents; K is the neighbour slot count (``max_neighbours``)."""

    actions: np.ndarray  #: (N, 2) physical action [rad, m/s^2] to apply
    combined: np.ndarray  #: (N, 2) physical action before the safety layer (``orca``: tracking the preferred velocity)
    status: np.ndarray  #: (N,) :class:`rlorca.safety.Status` codes (int8)
    violation: np.ndarray  #: (N,) [m/s] largest violation of the linearised constraints
    lines: Lines  #: (N, K, 2) ORCA half-planes in velocity space (``orca`` and ``rl-orca``)
    line_mask: np.ndarray  #: (N, K) which half-planes are real
    backing: np.ndarray  #: (N,) bool, the agent was backing off (its target was reverse)
    rows: np.ndarray  #: (N, K, 2) the half-planes in normalised action space, ``rows u >= rhs`` (``rl-orca``)
    rhs: np.ndarray  #: (N, K) [m/s]
    neighbours: np.ndarray | None = None  #: (N, K) indices of the neighbours used, -1 in empty slots
    obstacle_lines: np.ndarray | None = None
    """(N,) how many of each agent's lines, the first ones, are the static obstacles'; the
    line slots are then ``V + K`` wide (V the obstacle map's edges), the agents' lines right
    after the obstacles'."""


class Decision(NamedTuple):
    """One agent's decision."""

    action: np.ndarray  #: (2,) physical action [rad, m/s^2]
    combined: np.ndarray  #: (2,) physical action before the safety layer
    status: Status
    violation: float  #: [m/s]
    lines: Lines  #: (m + k, 2) the half-planes that were applied: m static obstacles', then k neighbours'
    neighbours: np.ndarray  #: (k,) indices into the observed neighbours, nearest first
    backing: bool = False  #: the agent was backing off (its target was reverse)
    rows: np.ndarray | None = None  #: (m + k, 2) the half-planes in normalised action space (``rl-orca``)
    rhs: np.ndarray | None = None  #: (m + k,) [m/s]
    obstacle_lines: int = 0  #: m, how many of the lines are the static obstacles'


# -- the reference, step by step --------------------------------------------------------------


def approach_speeds(distances: np.ndarray, bike: RobotModel, params: DecisionParams) -> np.ndarray:
    """[m/s] the top speed of agents ``distances (N,)`` [m] from their goals: ``max_speed``,
    or less near the goal (``DecisionParams.approach_decel``)."""
    if params.approach_decel <= 0.0:
        return np.full(np.shape(distances), bike.max_speed)
    return np.minimum(bike.max_speed, np.sqrt(2.0 * params.approach_decel * np.asarray(distances, dtype=float)))


def action_box(states, goals, arrived, backing, bike: RobotModel, params: DecisionParams, dt: float):
    """Step 2: normalised bounds ``(lo, hi) (N, 2)``. Forward only, or down to
    ``-reverse_speed`` while backing off; no faster than :func:`approach_speeds` (an arrived
    agent parks at ``park_decel`` instead: no approach limit)."""
    to_goal = goals - states[:, POSITION]
    goal_dist = np.sqrt(to_goal[:, 0] * to_goal[:, 0] + to_goal[:, 1] * to_goal[:, 1])
    top = np.where(arrived, bike.max_speed, approach_speeds(goal_dist, bike, params))
    reverse = min(params.reverse_speed, -bike.min_speed)
    return bike.action_box(states, dt, np.where(backing, -reverse, 0.0), top)


def standing_neighbours(nbr_velocities: np.ndarray, params: DecisionParams) -> np.ndarray:
    """``(N, K)`` which neighbours are slower than ``standing_speed``."""
    return np.einsum("nki,nki->nk", nbr_velocities, nbr_velocities) < params.standing_speed**2


def orca_constraints(states, velocities, nbr_positions, nbr_velocities, radii, nbr_radii,
                     params: DecisionParams, dt: float) -> Lines:
    """Step 3: one ORCA half-plane ``(N, K, 2)`` per neighbour slot, in velocity space, for
    discs of ``radii (N,)`` and ``nbr_radii (N, K)`` [m] (the combined radius, each enlarged
    by ``safety_margin``; each side takes its share whatever its size); a standing neighbour
    gets ``standing_time_horizon`` and ``standing_responsibility``."""
    standing = standing_neighbours(nbr_velocities, params)
    return orca_lines(
        states[:, POSITION], velocities, radii + params.safety_margin, nbr_positions, nbr_velocities,
        nbr_radii + params.safety_margin,
        np.where(standing, params.standing_time_horizon, params.time_horizon), dt,
        np.where(standing, params.standing_responsibility, 0.5),
    )


def obstacle_constraints(states, velocities, radii, obstacles: ObstacleMap, bike: RobotModel,
                         params: DecisionParams) -> list[Lines]:
    """Step 3b: each agent's ORCA half-planes of the static obstacle edges in its range
    (:func:`rlorca.obstacles.obstacle_lines`, RVO2's), its radius (``radii (N,)`` [m]) enlarged by
    ``safety_margin`` as against its neighbours, over ``time_horizon_obst``, pushed out at
    ``obstacle_push`` inside the margin; the agent takes all of the avoidance (an obstacle
    does not move)."""
    lines = []
    for state, velocity, r in zip(states, velocities, radii + params.safety_margin):
        reach = default_obstacle_range(params.time_horizon_obst, bike.max_speed, float(r))
        lines.append(obstacle_lines(state[POSITION], velocity, float(r), obstacles, params.time_horizon_obst, reach,
                                    push_rate=params.obstacle_push))
    return lines


def stack_lines(obstacle: list[Lines], agents: Lines, agent_mask: np.ndarray, obstacle_slots: int):
    """Each agent's obstacle lines first, then its neighbours' (slots ``obstacle_slots + K``):
    ``(Lines (N, V + K, 2), mask (N, V + K), obstacle line counts (N,))``."""
    n, k = agent_mask.shape
    width = obstacle_slots + k
    points, directions = np.zeros((n, width, 2)), np.zeros((n, width, 2))
    mask = np.zeros((n, width), dtype=bool)
    counts = np.array([len(o.points) for o in obstacle], dtype=np.int64).reshape(n)
    for i, (own, m) in enumerate(zip(obstacle, counts)):
        points[i, :m], directions[i, :m], mask[i, :m] = own.points, own.directions, True
        points[i, m:m + k], directions[i, m:m + k] = agents.points[i], agents.directions[i]
        mask[i, m:m + k] = agent_mask[i]
    return Lines(points, directions), mask, counts


def stale_margins(position, velocity, nbr_positions, nbr_velocities, age: float) -> np.ndarray:
    """[m] ``(M,)`` how much larger each neighbour's disc is taken when what the agent knows
    of it is ``age`` [s] old: what that neighbour could take from the gap by stopping before
    the agent learns of it, ``age * max(0, min(v . e, w . e))`` (``velocity (2,)``, the
    agent's [m/s]; ``w`` the neighbour's, from ``nbr_velocities (M, 2)``; ``e`` the unit vector
    from ``position (2,)`` to the neighbour at ``nbr_positions (M, 2)``; 0 for one on top of it).

    Why: a neighbour ahead that drives on away from the agent at ``w . e`` may brake to a stop
    (at any rate its limits allow) at the moment of the data; the agent learns of it ``age``
    later and only then answers, so, following at ``v . e``, it ends up to ``age`` times the
    smaller of the two speeds nearer than it would on fresh data (both braking alike from the
    same speed: exactly that, a test steps it). A neighbour that stands, comes towards the
    agent or moves off sideways takes nothing from the gap by stopping. Data of age 0
    (lockstep) get 0: nothing changes there.
    """
    offset = np.asarray(nbr_positions, dtype=float).reshape(-1, 2) - np.asarray(position, dtype=float)[:2]
    distance = np.sqrt(offset[:, 0] * offset[:, 0] + offset[:, 1] * offset[:, 1])
    e = offset / np.maximum(distance, 1e-9)[:, None]
    e[distance <= 1e-9] = 0.0
    vx, vy = (float(v) for v in np.asarray(velocity, dtype=float).reshape(2))
    mine = e[:, 0] * vx + e[:, 1] * vy  # each dot product in this order (a matrix product's BLAS may fuse)
    theirs = np.einsum("mi,mi->m", e, np.asarray(nbr_velocities, dtype=float).reshape(-1, 2))
    return float(age) * np.maximum(np.minimum(mine, theirs), 0.0)


def policy_action(states, velocities, goals, nbr_pos, nbr_vel, nbr_mask, policy: Policy,
                  params: DecisionParams, nudges: np.ndarray | None = None) -> np.ndarray:
    """Step 4: the combined normalised action ``(N, 2)`` of the policy over each agent's
    neighbours (the absent neighbour for an agent with none), its turning command moved by
    ``params.nudge`` times ``nudges (N,)`` (:mod:`rlorca.nudge`; None: not moved) and kept
    in [-1, 1]."""
    lonely = ~np.any(nbr_mask, axis=-1)
    if np.any(lonely):
        ghost_pos, ghost_vel = absent_neighbour(states, params.sensing_range)
        nbr_pos, nbr_vel, nbr_mask = nbr_pos.copy(), nbr_vel.copy(), nbr_mask.copy()
        nbr_pos[lonely, 0] = ghost_pos[lonely]
        nbr_vel[lonely, 0] = ghost_vel[lonely]
        nbr_mask[lonely, 0] = True
    per_nbr = policy(observe(states, velocities, goals, nbr_pos, nbr_vel))
    dist = pseudo_distance(states[:, None, POSITION] - nbr_pos, nbr_vel, params.beta)
    combined = combine_actions(per_nbr, combination_weights(dist, params.alpha, nbr_mask))
    if nudges is not None:
        combined[:, 0] = np.clip(combined[:, 0] + params.nudge * np.asarray(nudges, dtype=float), -1.0, 1.0)
    return combined


def action_rows(states, start, lines: Lines, bike: RobotModel, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Step 5a: the half-planes ``n.v >= n.p`` in the normalised action ``u``, through the
    velocity ``v ~= A_v a + b_v`` linearised at ``start (N, 2)`` (paper eqs. (linear),
    (cons)): rows ``(N, K, 2)`` and right-hand sides ``(N, K)`` of ``rows u >= rhs``."""
    scale = bike.action_scale
    jac, offset = bike.velocity_jacobian(states, start * scale, dt)
    jac_u = jac * scale  # columns per unit of normalised action; b_v is exact at `start`
    normals = lines.normals
    rows = np.einsum("nki,nij->nkj", normals, jac_u)
    rhs = np.einsum("nki,nki->nk", normals, lines.points) - np.einsum("nki,ni->nk", normals, offset)
    return rows, rhs


def qp_steer_weights(positions: np.ndarray, nbr_positions: np.ndarray, standing: np.ndarray, nbr_mask: np.ndarray,
                     backing: np.ndarray, params: DecisionParams) -> np.ndarray:
    """The QP's ``steer_weight`` ``(N,)`` for agents at ``positions (N, 2)``: ``params.steer_weight``,
    or 1 while backing off or with a standing neighbour (``standing (N, K)``, real where
    ``nbr_mask``) within ``steer_weight_range`` (neighbours at ``nbr_positions (N, K, 2)``)."""
    off = nbr_positions - positions[:, None, :]
    near = np.einsum("nki,nki->nk", off, off) < params.steer_weight_range ** 2
    plain = backing | np.any(near & standing & nbr_mask, axis=1)
    return np.where(plain, 1.0, float(params.steer_weight))


def safe_action(aim, start, rows, rhs, mask, lo, hi, weight, brake, hard=None):
    """Step 5b: the normalised action nearest ``aim (N, 2)`` that meets ``rows u >= rhs``
    (real where ``mask (N, K)``) inside the box (paper eq. (mca), :mod:`rlorca.safety`);
    ``start`` (the aim clipped to the box) where it already does; where no action does, the
    least largest violation of the neighbours' rows with each agent's first ``hard (N,)``
    rows (the static obstacles') kept whole, among the actions no worse than ``brake (N, 2)``
    for every row if given (:func:`brake_action`; None: among all). Returns ``(actions (N,
    2), status (N,), violation (N,))``."""
    n = len(aim)
    actions, status, violation = start.copy(), np.full(n, Status.FREE, dtype=np.int8), np.zeros(n)
    slack = np.einsum("nkj,nj->nk", rows, start) - rhs
    unsafe = np.flatnonzero(np.any((slack < -FEASIBILITY_TOL) & mask, axis=-1))
    if len(unsafe):
        actions[unsafe], status[unsafe], violation[unsafe] = filter_batch(
            aim[unsafe], rows[unsafe], rhs[unsafe], mask[unsafe], lo[unsafe], hi[unsafe], weight[unsafe],
            None if brake is None else brake[unsafe], None if hard is None else np.asarray(hard)[unsafe])
    return actions, status, violation


def stopping_path_blocked(states, actions, nbr_positions, nbr_velocities, nbr_mask, radii, nbr_radii,
                          bike: RobotModel, dt: float, margin: float = 0.0) -> np.ndarray:
    """``(N,)`` bool: whose stopping path under the physical ``actions (N, 2)`` and the farthest
    one of its neighbours ahead could come do not both fit in the free way between them (the
    rule of ``DecisionParams.stopping_guard``). Neighbours at ``nbr_positions (N, K, 2)`` with
    velocities ``nbr_velocities (N, K, 2)``, real where ``nbr_mask``; discs ``radii (N,)`` and
    ``nbr_radii (N, K)``, their sum grown by ``margin`` [m].

    The agent's path runs along the step's mean velocity ``w`` (the model's, linearised at the
    action itself, where it is exact) for ``|w| dt`` and then as far as braking at
    ``max_accel`` takes from ``|w| + max_accel dt / 2`` (the most the speed can be at the
    step's end). The free way to neighbour j is how far the agent's disc goes along that line
    before it touches j's (none: j is behind or beside it). The farthest j could come along the
    line towards the agent, from its speed ``c`` that way now (negative: going away), is one
    step at ``max_accel`` towards it and then braking at ``max_accel``: ``c dt + max_accel dt^2
    / 2 + c' |c'| / (2 max_accel)`` with ``c' = c + max_accel dt`` (the agent's own
    ``max_accel`` stands for the neighbour's). So if both brake from the next step on, whatever
    j does in this one, the two stop apart."""
    jac, offset = bike.velocity_jacobian(states, actions, dt)
    wx = jac[:, 0, 0] * actions[:, 0] + jac[:, 0, 1] * actions[:, 1] + offset[:, 0]
    wy = jac[:, 1, 0] * actions[:, 0] + jac[:, 1, 1] * actions[:, 1] + offset[:, 1]
    speed = np.sqrt(wx * wx + wy * wy)
    moving = speed > 1e-12
    ux, uy = wx / np.where(moving, speed, 1.0), wy / np.where(moving, speed, 1.0)
    decel = float(bike.max_accel)
    top = speed + 0.5 * decel * dt
    path = speed * dt + top * top / (2.0 * decel)
    dx = nbr_positions[..., 0] - states[:, None, 0]
    dy = nbr_positions[..., 1] - states[:, None, 1]
    along = dx * ux[:, None] + dy * uy[:, None]
    lateral_sq = dx * dx + dy * dy - along * along
    reach = radii[:, None] + nbr_radii + margin
    ahead = nbr_mask & (along > 0.0) & (lateral_sq < reach * reach)
    free = np.maximum(along - np.sqrt(np.maximum(reach * reach - lateral_sq, 0.0)), 0.0)
    c = -(nbr_velocities[..., 0] * ux[:, None] + nbr_velocities[..., 1] * uy[:, None])  # towards the agent
    c1 = c + decel * dt
    theirs = c * dt + 0.5 * decel * dt * dt + c1 * np.abs(c1) / (2.0 * decel)
    return moving & np.any(ahead & (path[:, None] + theirs > free), axis=1)


STOPPING_BLEND_STEPS = 8
"""Bisection steps of ``DecisionParams.stopping_blend``: the fraction kept is exact to 1/256."""


def stopping_guard_actions(states, actions, blocked, brake, nbr_positions, nbr_velocities, nbr_mask, radii, nbr_radii,
                           bike: RobotModel, params: DecisionParams, dt: float) -> np.ndarray:
    """The normalised actions ``(N, 2)`` after ``DecisionParams.stopping_guard``: where
    ``blocked (N,)`` (:func:`stopping_path_blocked` of the filter's ``actions``), ``brake (N,
    2)`` (:func:`brake_action`), or with ``stopping_blend`` the least braking that passes
    the rule: from the brake's acceleration under the filter's own turning command
    (``stopping_keep_turning``; from the brake itself where that does not pass either, without
    that switch, and with ``no_worse_than_braking``, whose guarantee holds on the segment from
    the brake to the filter's action, both ends being no worse than braking for any
    half-plane), the action the largest fraction ``t`` of
    the way to the filter's that passes, ``t`` from :data:`STOPPING_BLEND_STEPS` halvings of
    [0, 1] (0 where no fraction passes). Every action this returns passes the rule or is the
    brake, and one bisection step further towards the filter's does not pass it."""
    if not params.stopping_blend:
        return np.where(blocked[:, None], brake, actions)
    idx = np.flatnonzero(blocked)
    states, aims = states[idx], actions[idx]
    nbrs = (nbr_positions[idx], nbr_velocities[idx], nbr_mask[idx], radii[idx], nbr_radii[idx])

    def passes(trial):
        return ~stopping_path_blocked(states, trial * bike.action_scale, *nbrs, bike, dt, params.safety_margin)

    base = brake[idx].copy()
    if params.stopping_keep_turning and not params.no_worse_than_braking:  # see the docstring
        turning = np.stack([aims[:, 0], base[:, 1]], axis=1)
        base[:, 0] = np.where(passes(turning), aims[:, 0], base[:, 0])
    step = aims - base
    t_lo, t_hi = np.zeros(len(idx)), np.ones(len(idx))
    for _ in range(STOPPING_BLEND_STEPS):
        mid = 0.5 * (t_lo + t_hi)
        ok = passes(base + mid[:, None] * step)
        t_hi, t_lo = np.where(ok, t_hi, mid), np.where(ok, mid, t_lo)
    out = actions.copy()
    out[idx] = base + t_lo[:, None] * step
    return out


def brake_action(states, lo, hi, bike: RobotModel, dt: float) -> np.ndarray:
    """The normalised action ``(N, 2)`` the safety filter holds admissible when the
    constraints are infeasible: braking towards standing still as hard as the robot can
    (``max_accel``), straight wheels, inside the box (:func:`park` at full deceleration)."""
    return bike.park(states, bike.max_accel, lo, hi, dt) / bike.action_scale


def orca_action(states, goals, lines: Lines, line_mask, bike: RobotModel, params: DecisionParams, dt: float,
                hard: np.ndarray | None = None):
    """``orca``: the preferred velocity straight at the goal (``goal_gain``), ORCA's LP when
    it breaks a half-plane (keeping each agent's first ``hard (N,)`` lines, the static
    obstacles', whole as RVO2 does), tracked by the robot's controller. Returns ``(actions,
    combined (tracking the preferred velocity), status, violation)``."""
    to_goal = goals - states[:, POSITION]
    dist = np.sqrt(to_goal[:, 0] * to_goal[:, 0] + to_goal[:, 1] * to_goal[:, 1])
    pref_speed = np.minimum(bike.max_speed, params.goal_gain * dist)
    preferred = to_goal * (pref_speed / np.maximum(dist, 1e-12))[:, None]
    chosen = preferred.copy()
    n = len(states)
    status, violation = np.full(n, Status.FREE, dtype=np.int8), np.zeros(n)
    for i in range(n):
        sub = Lines(lines.points[i][line_mask[i]], lines.directions[i][line_mask[i]])
        if len(sub.points) == 0 or np.all(sub.slack(preferred[i]) >= -FEASIBILITY_TOL):
            continue
        chosen[i], feasible = solve_velocity(sub, preferred[i], bike.max_speed, 0 if hard is None else int(hard[i]))
        status[i] = Status.SOLVED if feasible else Status.RELAXED
        violation[i] = max(0.0, float(-np.min(sub.slack(chosen[i]))))
    return bike.track(states, chosen, dt), bike.track(states, preferred, dt), status, violation


def park(states, lo, hi, bike: RobotModel, params: DecisionParams, dt: float) -> np.ndarray:
    """An arrived agent's physical action: brake towards standing at ``park_decel`` (``rl-orca``
    with ``stopping_guard``: at ``max_accel`` instead where that soft stop is blocked, as for a
    driving agent; :func:`decide_batch`)."""
    return bike.park(states, params.park_decel, lo, hi, dt)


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
    bike: RobotModel = BicycleParams(),
    params: DecisionParams = DecisionParams(),
    dt: float = DT,
    radii: np.ndarray | None = None,
    nbr_radii: np.ndarray | None = None,
    obstacles: ObstacleMap | None = None,
    nudges: np.ndarray | None = None,
) -> DecisionBatch:
    """The reference decision of N agents of one robot model ``bike`` from one frozen snapshot.

    ``states (N, 4)``, ``velocities (N, 2)`` (mean over the last step), ``goals (N, 2)``;
    neighbour slots ``nbr_positions, nbr_velocities (N, K, 2)`` (nearest first) with
    ``nbr_mask (N, K)`` telling which slots hold a neighbour; ``arrived (N,)`` agents park;
    ``backing (N,)`` agents back off (:mod:`rlorca.recovery`; ``rl-orca`` only). ``policy``
    may be None for ``orca``. ``radii (N,)`` and ``nbr_radii (N, K)`` [m] are the discs'
    (default: ``bike.radius`` for everyone). ``obstacles``: the static map, whose
    half-planes come before the neighbours' (:func:`stack_lines`). ``nudges (N,)``: each
    agent's symmetry-breaking number in [-1, 1) (:mod:`rlorca.nudge`; None: no perturbation).
    """
    method = Method.parse(method)
    states, velocities, goals = (np.asarray(a, dtype=float) for a in (states, velocities, goals))
    nbr_positions = np.asarray(nbr_positions, dtype=float)
    nbr_velocities = np.asarray(nbr_velocities, dtype=float)
    nbr_mask = np.asarray(nbr_mask, dtype=bool)
    n, k = nbr_mask.shape
    radii = np.full(n, float(bike.radius)) if radii is None else np.asarray(radii, dtype=float).reshape(n)
    nbr_radii = np.full((n, k), float(bike.radius)) if nbr_radii is None else np.asarray(nbr_radii, dtype=float)
    arrived = np.zeros(n, dtype=bool) if arrived is None else np.asarray(arrived, dtype=bool)
    backing = np.zeros(n, dtype=bool) if backing is None else np.asarray(backing, dtype=bool)
    backing = backing & ~arrived if method is Method.RL_ORCA else np.zeros(n, dtype=bool)
    scale = bike.action_scale
    rows, rhs = np.zeros((n, k, 2)), np.zeros((n, k))

    lo, hi = action_box(states, goals, arrived, backing, bike, params, dt)  # step 2
    if method is Method.RL:
        lines = Lines(np.zeros((n, k, 2)), np.zeros((n, k, 2)))
        line_mask = np.zeros((n, k), dtype=bool)
    else:
        lines = orca_constraints(states, velocities, nbr_positions, nbr_velocities, radii, nbr_radii, params,
                                 dt)  # step 3
        line_mask = nbr_mask
    obstacle_count = np.zeros(n, dtype=np.int64)
    if obstacles:
        mine = (obstacle_constraints(states, velocities, radii, obstacles, bike, params) if method is not Method.RL
                else [Lines(np.zeros((0, 2)), np.zeros((0, 2)))] * n)  # step 3b
        lines, line_mask, obstacle_count = stack_lines(mine, lines, line_mask, obstacles.edge_count)
        rows, rhs = np.zeros(lines.points.shape), np.zeros(line_mask.shape)

    if method is Method.ORCA:
        actions, combined, status, violation = orca_action(states, goals, lines, line_mask & ~arrived[:, None],
                                                           bike, params, dt, obstacle_count)
    else:
        aim = policy_action(states, velocities, goals, nbr_positions, nbr_velocities, nbr_mask, policy, params,
                            nudges)
        combined = aim * scale  # step 4
        if np.any(backing):  # the QP starts from full reverse instead of the policy's action
            aim = np.where(backing[:, None], back_off_target(states[:, HEADING], goals - states[:, POSITION]), aim)
        start = np.clip(aim, lo, hi)
        if method is Method.RL:
            actions, status, violation = start, np.full(n, Status.UNFILTERED, dtype=np.int8), np.zeros(n)
        else:
            rows, rhs = action_rows(states, start, lines, bike, dt)  # step 5
            active = line_mask & ~arrived[:, None]
            rows, rhs = np.where(active[..., None], rows, 0.0), np.where(active, rhs, 0.0)
            weight = qp_steer_weights(states[:, POSITION], nbr_positions, standing_neighbours(nbr_velocities, params),
                                      nbr_mask, backing, params)
            brake = brake_action(states, lo, hi, bike, dt) if params.no_worse_than_braking else None
            actions, status, violation = safe_action(aim, start, rows, rhs, active, lo, hi, weight, brake,
                                                     obstacle_count)
            if params.stopping_guard:  # brake where the two stopping paths would not fit in the gap
                blocked = stopping_path_blocked(states, actions * scale, nbr_positions, nbr_velocities, nbr_mask,
                                                radii, nbr_radii, bike, dt, params.safety_margin)
                if np.any(blocked):
                    actions = stopping_guard_actions(states, actions, blocked, brake_action(states, lo, hi, bike, dt),
                                                     nbr_positions, nbr_velocities, nbr_mask, radii, nbr_radii, bike,
                                                     params, dt)
        actions = actions * scale

    if np.any(arrived):
        brake = park(states, lo, hi, bike, params, dt)
        combined = np.where(arrived[:, None], brake, combined)
        if method is Method.RL_ORCA and params.stopping_guard:  # the park brake is guarded, braking outright
            blocked = stopping_path_blocked(states, brake, nbr_positions, nbr_velocities, nbr_mask, radii, nbr_radii,
                                            bike, dt, params.safety_margin)
            brake = np.where(blocked[:, None], brake_action(states, lo, hi, bike, dt) * scale, brake)
        actions = np.where(arrived[:, None], brake, actions)
        status = np.where(arrived, np.int8(Status.ARRIVED), status).astype(np.int8)
        violation = np.where(arrived, 0.0, violation)
    return DecisionBatch(actions, combined, status, violation, lines, line_mask, backing, rows, rhs,
                         obstacle_lines=obstacle_count)


# -- the entry points: compiled where built, the reference otherwise ---------------------------


def _kernel_problem() -> str | None:
    """Why the compiled decision cannot be used (None: it can)."""
    if _kernel is None:
        return "it is not built (pip install -e . builds rlorca/_kernel.c)"
    names = getattr(_kernel, "PARAMS", ())
    if set(names) != set(_KERNEL_PARAMS) or tuple(getattr(_kernel, "STATUSES", ())) != tuple(s.name for s in Status) \
            or tuple(getattr(_kernel, "METHODS", ())) != tuple(m.value for m in Method) \
            or tuple(getattr(_kernel, "MODELS", ())) != tuple(MODELS) or not hasattr(_kernel, "OneAgent"):
        return ("the built rlorca/_kernel is out of date with rlorca.decision (parameters, statuses, methods, "
                "robot models or its one-agent entry differ; rebuild it with pip install -e .)")
    return None


_MODEL_FIELDS = tuple(dict.fromkeys(f.name for cls in MODELS.values() for f in dataclasses.fields(cls)
                                    if f.name != "radius"))
"""Every robot model's parameters but the radius (which travels per agent): the kernel's."""
_KERNEL_PARAMS = (tuple(f.name for f in dataclasses.fields(DecisionParams)) + _MODEL_FIELDS
                  + ("goal_clip", "dt", "method", "model"))


KERNEL_PROBLEM = _kernel_problem()
"""Why the decision runs the numpy reference (None: it runs compiled)."""
_warned = False
_reference_only = False


@contextlib.contextmanager
def reference_decision():
    """Inside the block every entry point decides with the numpy reference (to compare the
    two, or to time the reference), kernel or not."""
    global _reference_only
    before, _reference_only = _reference_only, True
    try:
        yield
    finally:
        _reference_only = before


def _use_kernel(bike) -> bool:
    global _warned
    if _reference_only:
        return False
    if _kernel is not None and KERNEL_PROBLEM is None and MODELS.get(getattr(bike, "name", None)) is type(bike):
        return True
    if not _warned:
        _warned = True
        why = KERNEL_PROBLEM or f"it knows no robot model {type(bike).__name__}"
        print(f"rlorca: deciding with the numpy reference, not the compiled decision: {why}", file=sys.stderr)
    return False


@functools.lru_cache(maxsize=64)
def _kernel_params(params: DecisionParams, bike: RobotModel, goal_clip: float, dt: float, method: Method) -> dict:
    """The kernel's parameters by name (rlorca/_kernel.c's PARAMS and STATUSES): the robot
    model's own (its radius aside: that travels per agent), 0 for the other models' fields."""
    values = dataclasses.asdict(params)
    values.update({name: getattr(bike, name, 0.0) for name in _MODEL_FIELDS})
    values.update(goal_clip=goal_clip, dt=dt, method=_kernel.METHODS.index(method.value),
                  model=_kernel.MODELS.index(bike.name))
    values = {name: float(v) for name, v in values.items()}
    values.update({f"status_{s.name}": int(s) for s in Status})
    return values


_BUFFERS: dict[int, tuple[ObstacleMap, dict]] = {}  # id(map) -> (map, its kernel buffers), the maps in use


def _obstacle_buffers(obstacles: ObstacleMap | None) -> dict:
    """The static map as the kernel's ``obst_*`` buffers (empty for none), built once per map."""
    if not obstacles:
        return {"obst_points": np.zeros((0, 2)), "obst_dirs": np.zeros((0, 2)), "obst_next": np.zeros(0, np.int64),
                "obst_prev": np.zeros(0, np.int64), "obst_convex": np.zeros(0, bool)}
    cached = _BUFFERS.get(id(obstacles))
    if cached is not None and cached[0] is obstacles:
        return cached[1]
    buffers = {"obst_points": np.ascontiguousarray(obstacles.points),
               "obst_dirs": np.ascontiguousarray(obstacles.directions),
               "obst_next": np.ascontiguousarray(obstacles.next_, dtype=np.int64),
               "obst_prev": np.ascontiguousarray(obstacles.prev, dtype=np.int64),
               "obst_convex": np.ascontiguousarray(obstacles.convex, dtype=bool)}
    if len(_BUFFERS) >= 8:
        _BUFFERS.clear()
    _BUFFERS[id(obstacles)] = (obstacles, buffers)
    return buffers


@functools.lru_cache(maxsize=16)
def _first_true(n: int) -> np.ndarray:
    """``(n + 1, n)`` bool, row c True in its first c columns: which of n line slots hold one
    of c lines, looked up by row (cheaper than a broadcast comparison per call). Read-only:
    it is shared."""
    table = np.tri(n + 1, n, -1, dtype=bool)
    table.setflags(write=False)
    return table


def _decide_compiled(states, velocities, goals, arrived, backing, nudges, radii, skip, others_pos, others_vel,
                     others_radius, *, policy: Policy | None, method: Method, bike: RobotModel,
                     params: DecisionParams, dt: float, obstacles: ObstacleMap | None = None) -> DecisionBatch:
    n, k = len(states), int(params.max_neighbours)
    slots = k + (obstacles.edge_count if obstacles else 0)  # line slots: the obstacles' first
    out = {name: np.empty((n, fixed + per_k * k + per_line * slots), dtype=np.dtype(code))
           for name, code, fixed, per_k, per_line in _kernel.OUTPUTS}
    goal_clip = policy.goal_clip if policy is not None else 1.0
    net = None if method is Method.ORCA else (policy._widths, policy._theta, policy.inv_scale)
    _kernel.decide(
        params=_kernel_params(params, bike, float(goal_clip), float(dt), method), policy=net,
        others_pos=np.ascontiguousarray(others_pos, dtype=float), others_vel=np.ascontiguousarray(others_vel, dtype=float),
        others_radius=np.ascontiguousarray(others_radius, dtype=float), **_obstacle_buffers(obstacles),
        states=np.ascontiguousarray(states, dtype=float),
        radius=np.ascontiguousarray(radii, dtype=float), skip=np.ascontiguousarray(skip, dtype=np.int64),
        velocities=np.ascontiguousarray(velocities, dtype=float), goals=np.ascontiguousarray(goals, dtype=float),
        arrived=np.ascontiguousarray(arrived, dtype=bool), backing=np.ascontiguousarray(backing, dtype=bool),
        nudges=np.ascontiguousarray(nudges, dtype=float), **out,
    )
    status, violation, actions = out["status"][:, 0], out["violation"][:, 0], out["actions"]
    if method is Method.ORCA:  # the kernel chose the velocities; the robot's controller tracks them
        moving = np.flatnonzero(status != Status.ARRIVED)
        if len(moving):
            actions[moving] = bike.track(states[moving], out["velocity"][moving], dt)
            out["combined"][moving] = bike.track(states[moving], out["preferred"][moving], dt)
    rows, rhs = out["rows"].reshape(n, slots, 2), out["rhs"]
    count = out["count"][:, 0]
    table = out["lines"].reshape(n, slots, 4)
    line_mask = np.zeros((n, slots), dtype=bool) if method is Method.RL else np.take(_first_true(slots), count, axis=0)
    return DecisionBatch(actions, out["combined"], status, violation, Lines(table[..., :2], table[..., 2:]),
                         line_mask, out["backed"][:, 0], rows, rhs, out["neighbours"],
                         obstacle_lines=out["obstacle_count"][:, 0])


def policy_for(policy, model: RobotModel) -> Policy | None:
    """The policy an agent of ``model`` decides with: ``policy`` itself, or from a mapping
    of model names to policies (a mixed fleet, each model with its own trained policy)."""
    if isinstance(policy, Mapping):
        return policy.get(model.name)
    return policy


def _merge(n: int, k: int, parts: list[tuple[np.ndarray, DecisionBatch]]) -> DecisionBatch:
    """One batch of ``n`` agents from batches of groups of them (``parts``: indices, batch, the
    indices of a single part covering them all in order)."""
    if len(parts) == 1 and len(parts[0][0]) == n:
        return parts[0][1]
    first = parts[0][1]

    def gather(get):
        sample = get(first)
        out = np.zeros((n,) + sample.shape[1:], dtype=sample.dtype)
        for idx, batch in parts:
            out[idx] = get(batch)
        return out

    return DecisionBatch(
        gather(lambda b: b.actions), gather(lambda b: b.combined), gather(lambda b: b.status),
        gather(lambda b: b.violation), Lines(gather(lambda b: b.lines.points), gather(lambda b: b.lines.directions)),
        gather(lambda b: b.line_mask), gather(lambda b: b.backing), gather(lambda b: b.rows), gather(lambda b: b.rhs),
        gather(lambda b: b.neighbours), gather(lambda b: b.obstacle_lines))


def decide_crowd(
    states: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    arrived: np.ndarray | None = None,
    backing: np.ndarray | None = None,
    *,
    policy: "Policy | Mapping[str, Policy] | None",
    method: Method | str = Method.RL_ORCA,
    bike: "RobotModel | Fleet" = BicycleParams(),
    params: DecisionParams = DecisionParams(),
    dt: float = DT,
    obstacles: ObstacleMap | None = None,
    nudges: np.ndarray | None = None,
) -> DecisionBatch:
    """Every agent's decision, the N agents of ``states (N, 4)`` seeing each other (each its
    K nearest others in range); arguments as :func:`decide_batch`'s. ``bike`` may be a
    :class:`rlorca.dynamics.fleet.Fleet` (a model and a radius per agent): each model's
    agents decide with their own linearisation and ``policy_for`` their model."""
    method = Method.parse(method)
    states = np.asarray(states, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    goals = np.asarray(goals, dtype=float)
    n, k = len(states), int(params.max_neighbours)
    arrived = np.zeros(n, dtype=bool) if arrived is None else np.asarray(arrived, dtype=bool)
    backing = np.zeros(n, dtype=bool) if backing is None else np.asarray(backing, dtype=bool)
    nudges = np.zeros(n) if nudges is None else np.asarray(nudges, dtype=float).reshape(n)
    fleet = Fleet.of(bike, n)
    radii = fleet.radii
    parts = []
    table = None
    for model, g in fleet.groups:
        pol = policy_for(policy, model)
        if _use_kernel(model):
            mine = slice(None) if fleet.only_group is not None else g  # one model: every agent, no copies
            batch = _decide_compiled(states[mine], velocities[mine], goals[mine], arrived[mine], backing[mine],
                                     nudges[mine], radii[mine], g, states[:, POSITION], velocities, radii, policy=pol,
                                     method=method, bike=model, params=params, dt=dt, obstacles=obstacles)
        else:
            if table is None:
                table = neighbour_table(states[:, POSITION], params.max_neighbours, params.sensing_range)
            idx, mask = table[0][g], table[1][g]
            batch = decide_batch(states[g], velocities[g], goals[g], states[idx, :2], velocities[idx], mask,
                                 arrived[g], backing[g], policy=pol, method=method, bike=model, params=params, dt=dt,
                                 radii=radii[g], nbr_radii=radii[idx], obstacles=obstacles, nudges=nudges[g])
            batch = batch._replace(neighbours=np.where(mask, idx, -1))
        parts.append((g, batch))
    if not parts:
        return decide_batch(states, velocities, goals, np.zeros((0, k, 2)), np.zeros((0, k, 2)),
                            np.zeros((0, k), dtype=bool), policy=None, method=method, params=params, dt=dt,
                            obstacles=obstacles) \
            ._replace(neighbours=np.zeros((0, k), dtype=np.int64))
    return _merge(n, k, parts)


class _OneAgent:
    """The compiled decision of one agent at a time: a ``rlorca._kernel.OneAgent`` (the
    parameters, the policy's weights, the static map and the output buffers taken once, each
    call only the tick's own data; rlorca/_one_agent.h), and what :func:`_decide_compiled`
    does after the kernel for a batch of one, with the few numpy calls an agent process can
    afford every tick (each costs microseconds in a process that wakes with cold caches).
    :func:`decide` makes one per set of parameters in use (:func:`_one_agent`); tests hold
    it to the batch's bits."""

    def __init__(self, policy: Policy | None, method: Method, bike: RobotModel,
                 params: DecisionParams, dt: float, obstacles: ObstacleMap | None) -> None:
        k = int(params.max_neighbours)
        self.slots = k + (obstacles.edge_count if obstacles else 0)  # line slots: the obstacles' first
        self.out = {name: np.empty((1, fixed + per_k * k + per_line * self.slots), dtype=np.dtype(code))
                    for name, code, fixed, per_k, per_line in _kernel.OUTPUTS}
        self.radius = float(bike.radius)
        self.method, self.bike, self.dt = method, bike, dt
        goal_clip = policy.goal_clip if policy is not None else 1.0
        net = None if method is Method.ORCA else (policy._widths, policy._theta, policy.inv_scale)
        self.kernel = _kernel.OneAgent(params=_kernel_params(params, bike, float(goal_clip), float(dt), method),
                                       policy=net, radius=self.radius, **_obstacle_buffers(obstacles), **self.out)
        # Row 0 of each output, and the tables in their shapes, as views made once: a call
        # reads them with the same few methods (item, tolist, slices, copy), not a dozen.
        row = {name: buffer[0] for name, buffer in self.out.items()}
        self._violation, self._backed = row["violation"], row["backed"]
        self._neighbours, self._action, self._combined, self._rhs = (row["neighbours"], row["actions"],
                                                                     row["combined"], row["rhs"])
        self._lines, self._rows = row["lines"].reshape(self.slots, 4), row["rows"].reshape(self.slots, 2)

    def __call__(self, state, velocity, goal, nbr_positions, nbr_velocities, nbr_radii, arrived: bool,
                 backing: bool, nudge: float, pending=None, age: float = 0.0) -> Decision:
        status, k, m = self.kernel.decide(state, velocity, goal, nbr_positions, nbr_velocities, nbr_radii, arrived,
                                          backing, nudge, pending, age)[:3]
        # the kernel's outputs, as _decide_compiled turns them into a batch's, for row 0
        action, combined = self._action.copy(), self._combined.copy()
        if self.method is Method.ORCA and status != Status.ARRIVED:  # the robot's controller tracks them
            states = np.array([self.kernel.ahead()[0]])  # the state it decided from
            action = self.bike.track(states, self.out["velocity"], self.dt)[0]
            combined = self.bike.track(states, self.out["preferred"], self.dt)[0]
        used = m + k if self.method is not Method.RL else 0
        table = self._lines[:used].copy()  # the buffers are this object's
        return Decision(action, combined, _STATUSES[status], self._violation.item(0), Lines(table[:, :2], table[:, 2:]),
                        self._neighbours[:k].copy(), self._backed.item(0), self._rows[:used].copy(),
                        self._rhs[:used].copy(), m)


def _floats64(values):
    """``values`` as the compiled entry reads them: a tuple or list of numbers, or float64."""
    if type(values) is tuple or type(values) is list or (type(values) is np.ndarray and values.dtype == _F8):
        return values
    return np.asarray(values, dtype=float)


def _rows64(values, cols: int):
    """``values`` as float64 rows ``(M, cols)`` (``(M,)`` for one column), as they are if they
    already are (a view of a view's rows included: the kernel reads strides)."""
    if type(values) is np.ndarray and values.dtype == _F8 and values.ndim == (1 if cols == 1 else 2):
        return values
    values = np.asarray(values, dtype=float)
    return values.reshape(-1) if cols == 1 else values.reshape(-1, cols)


_F8 = np.dtype(float)
_STATUSES = tuple(Status)  # by code: Status(code) without the enum's call
assert all(int(status) == code for code, status in enumerate(_STATUSES))
_ONE_AGENT: dict[tuple, tuple[tuple, _OneAgent]] = {}  # ids of the parameters -> (them, their _OneAgent)


def _one_agent(policy, method: Method, bike, params, dt: float, obstacles) -> _OneAgent:
    """The :class:`_OneAgent` of these parameters, made on first use (looked up by identity:
    an agent process passes the same objects every tick; the entry keeps them alive)."""
    key = (id(policy), method, id(bike), id(params), dt, id(obstacles))
    entry = _ONE_AGENT.get(key)
    if entry is not None and entry[0][0] is policy and entry[0][1] is bike and entry[0][2] is params \
            and entry[0][3] is obstacles:
        return entry[1]
    if len(_ONE_AGENT) >= 64:
        _ONE_AGENT.clear()
    one = _OneAgent(policy, method, bike, params, dt, obstacles)
    _ONE_AGENT[key] = ((policy, bike, params, obstacles), one)
    return one


def one_agent(policy, method: Method | str, bike: RobotModel, params: DecisionParams, dt: float,
              obstacles: ObstacleMap | None = None):
    """The compiled decision :func:`decide` makes for these parameters, for a caller that
    decides every tick and sends only a few numbers of it (an agent process): its
    ``decide(state, velocity, goal, others, others_vel, others_radius, arrived, backing, nudge,
    pending, age)`` takes decide()'s arguments in that order (others the neighbours' positions,
    or a view's (M, 4) rows with others_vel None; nudge a float, pending None or a sequence of
    action pairs) and returns ``(status, neighbours, obstacle lines, action[0], action[1],
    combined[0], combined[1], violation, backing)`` in Python numbers, the same bits as
    decide()'s Decision; ``binding(tol)`` counts the lines binding at that action. None where
    decide() does more than the kernel: the reference decides (no kernel, or a robot model it
    does not know), or ``orca``, whose robot controller tracks the kernel's velocities in numpy."""
    method = Method.parse(method)
    if method is Method.ORCA or not _use_kernel(bike):
        return None
    return _one_agent(policy_for(policy, bike), method, bike, params, float(dt), obstacles).kernel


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
    bike: RobotModel = BicycleParams(),
    params: DecisionParams = DecisionParams(),
    dt: float = DT,
    nbr_radii: np.ndarray | None = None,
    obstacles: ObstacleMap | None = None,
    nudge: float = 0.0,
    pending=(),
    age: float = 0.0,
) -> Decision:
    """One agent's decision from its own ``state (4,)``, ``velocity (2,)``, ``goal (2,)`` and
    every neighbour it observed, ``nbr_positions, nbr_velocities (M, 2)`` (or
    ``nbr_positions (M, 4)``, rows ``[x, y, vx, vy]`` as a view holds them, with
    ``nbr_velocities`` None) and ``nbr_radii (M,)`` [m] (default: the agent's own radius,
    ``bike.radius``) in any order and range (the K nearest within sensing range are chosen,
    ties by the order given), the static map ``obstacles`` and its symmetry-breaking number
    ``nudge`` (:func:`rlorca.nudge.nudge`): what an agent process runs every tick.

    On old data (an agent process in realtime, whose answer lands ``len(pending)`` ticks
    after its view): its own state and velocity are first rolled forward over ``pending``,
    the physical actions it has sent for those ticks (:func:`rlorca.dynamics.roll_forward`),
    and the neighbours, whose data are ``age`` [s] old, moved on at their velocity for
    ``age`` with their discs grown by :func:`stale_margins` (0: as they are)."""
    method = method if type(method) is Method else Method.parse(method)  # the enum's call costs a live agent
    policy = policy_for(policy, bike)
    if _use_kernel(bike):
        one = _one_agent(policy, method, bike, params, float(dt), obstacles)
        rows = nbr_velocities is None
        return one(_floats64(state), _floats64(velocity), _floats64(goal), _rows64(nbr_positions, 4 if rows else 2),
                   None if rows else _rows64(nbr_velocities, 2), None if nbr_radii is None else _rows64(nbr_radii, 1),
                   bool(arrived), bool(backing), float(nudge), pending or None, float(age))
    if nbr_velocities is None:  # a view's rows
        nbr_positions = np.asarray(nbr_positions, dtype=float).reshape(-1, 4)
        nbr_positions, nbr_velocities = nbr_positions[:, :2], nbr_positions[:, 2:]
    state, velocity = np.asarray(state, dtype=float), np.asarray(velocity, dtype=float)
    if pending:
        from rlorca.dynamics import roll_forward

        state, velocity = (np.array(x) for x in roll_forward(bike, state.tolist(), velocity.tolist(), pending, dt))
    states = state.reshape(1, -1)
    velocities = velocity.reshape(1, 2)
    goals = np.asarray(goal, dtype=float).reshape(1, 2)
    nbr_positions = np.asarray(nbr_positions, dtype=float).reshape(-1, 2)
    nbr_velocities = np.asarray(nbr_velocities, dtype=float).reshape(-1, 2)
    radius = float(bike.radius)
    nbr_radii = (np.full(len(nbr_positions), radius) if nbr_radii is None
                 else np.asarray(nbr_radii, dtype=float).reshape(len(nbr_positions)))
    if age:
        nbr_positions = nbr_positions + nbr_velocities * float(age)
        nbr_radii = nbr_radii + stale_margins(states[0, :2], velocity, nbr_positions, nbr_velocities, float(age))
    flags = np.array([bool(arrived)]), np.array([bool(backing)])
    nudges = np.array([float(nudge)])
    chosen = nearest_within(states[0, :2], nbr_positions, params.max_neighbours, params.sensing_range)
    k = int(params.max_neighbours)
    slots = np.zeros(k, dtype=np.int64)
    slots[: len(chosen)] = chosen
    mask = (np.arange(k) < len(chosen))[None]
    pos = nbr_positions[slots][None] if len(nbr_positions) else np.zeros((1, k, 2))
    vel = nbr_velocities[slots][None] if len(nbr_velocities) else np.zeros((1, k, 2))
    rad = nbr_radii[slots][None] if len(nbr_radii) else np.full((1, k), radius)
    batch = decide_batch(states, velocities, goals, pos, vel, mask, *flags, policy=policy, method=method,
                         bike=bike, params=params, dt=dt, radii=np.array([radius]), nbr_radii=rad,
                         obstacles=obstacles, nudges=nudges)
    m = int(batch.obstacle_lines[0])
    used = m + len(chosen) if method is not Method.RL else 0
    lines = Lines(batch.lines.points[0, :used].copy(), batch.lines.directions[0, :used].copy())
    return Decision(batch.actions[0].copy(), batch.combined[0].copy(), Status(int(batch.status[0])),
                    float(batch.violation[0]), lines, chosen, bool(batch.backing[0]),
                    batch.rows[0, :used].copy(), batch.rhs[0, :used].copy(), m)
