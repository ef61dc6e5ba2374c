"""The in-process reference simulator: every agent in one process, no network.

Each tick has RVO2's two phases: every agent decides from the same frozen snapshot (states,
velocities, the K nearest neighbours within sensing range: :func:`rlorca.decision.decide_crowd`,
compiled where built), then every agent moves (the robot model's step).
:class:`rlorca.metrics.RunMetrics` watches the result. An agent decided here gets the same
bits as the agent process of the networked runtime that decides for it alone, so
``swarm eval`` and ``swarm launch --clock lockstep`` agree to the last bit. The phases are
also separate: :meth:`Simulator.decide` then :meth:`Simulator.advance`, so the networked
world, whose decisions come from the agent processes, moves the vehicles with the same code.

    sim = Simulator(make_scenario("swap", 4), policy=None, method="orca")
    while not sim.finished:
        record = sim.step()
    print(sim.summary())
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rlorca.dynamics import RobotModel, heading_velocity
from rlorca.dynamics.bicycle import DT, BicycleParams
from rlorca.dynamics.fleet import Fleet
from rlorca.detour import detour_goals, priorities
from rlorca.decision import DecisionBatch, DecisionParams, Method, decide_crowd
from rlorca.metrics import Event, MetricParams, RunMetrics
from rlorca.nudge import nudges
from rlorca.policy import Policy
from rlorca.recovery import Recovery, RecoveryParams
from rlorca.routes import RouteFollower
from rlorca.scenarios import Scenario


@dataclass
class TickRecord:
    """What happened in one tick: the snapshot decided on, the decisions and the result."""

    tick: int  #: index of the tick that ended (1 for the first step)
    time: float  #: [s] simulated time at its end
    states: np.ndarray  #: (N, 4) after the step
    velocities: np.ndarray  #: (N, 2) mean velocity over the step
    actions: np.ndarray  #: (N, 2) applied, physical (each agent's model's units)
    combined: np.ndarray  #: (N, 2) before the safety layer
    status: np.ndarray  #: (N,) rlorca.safety.Status codes
    events: list[Event] = field(default_factory=list)
    backing: np.ndarray | None = None  #: (N,) bool, agents backing off (rlorca.recovery)


class Simulator:
    """Runs one scenario with one method; ``step()`` until ``finished``. ``bike`` is every
    agent's robot model, or a :class:`rlorca.dynamics.fleet.Fleet` (one per agent); ``policy``
    a policy, or one per model name (a mixed fleet)."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        policy: "Policy | dict[str, Policy] | None",
        method: Method | str = Method.RL_ORCA,
        bike: "RobotModel | Fleet" = BicycleParams(),
        params: DecisionParams = DecisionParams(),
        metric_params: MetricParams = MetricParams(),
        recovery: RecoveryParams = RecoveryParams(),
        dt: float = DT,
    ) -> None:
        self.method = Method.parse(method)
        if self.method is not Method.ORCA and policy is None:
            raise ValueError(f"method {self.method.value!r} needs a policy")
        self.scenario = scenario
        self.policy = policy
        self.bike = bike
        self.params = params
        self.dt = dt
        self.states = np.array(scenario.starts, dtype=float)
        self.goals = np.array(scenario.goals, dtype=float)
        self.policy_goals = self.goals  #: the goals the policy aimed at in the last decide()
        self.nudges: np.ndarray | None = None  #: the agents' nudges in the last decide() (None: off)
        self.fleet = Fleet.of(bike, len(self.states))
        self.velocities = heading_velocity(self.states)  # before the first step
        self.obstacles = scenario.obstacle_map  #: the static map (empty for none)
        self.routes = RouteFollower(self.obstacles, self.fleet.radii, turn_radii=self.fleet.min_turn_radii)
        self.metrics = RunMetrics(
            self.states, self.goals, self.fleet.radii, self.fleet.max_speeds, dt, metric_params,
            obstacles=self.obstacles or None,
        )
        self.recovery = Recovery(self.states[:, :2], recovery)
        self.ids = np.arange(len(self.states))  #: (N,) agent ids, as the networked run numbers them
        self.tick = 0
        self.max_ticks = int(round(scenario.max_time / dt))

    @property
    def time(self) -> float:
        """[s] simulated time."""
        return self.tick * self.dt

    @property
    def stop_reason(self) -> str | None:
        """Why the run is over: "arrived", "deadlock", "max_time"; None while it goes on."""
        return self.metrics.stop_reason(self.max_ticks)

    @property
    def finished(self) -> bool:
        return self.stop_reason is not None

    def step(self) -> TickRecord:
        """Decide for every agent from the current snapshot, then move them all."""
        decision = self.decide()
        return self.advance(decision.actions, decision.combined, decision.status, decision.backing)

    def decide(self) -> DecisionBatch:
        """Every agent's decision from the current snapshot (the first phase of a tick)."""
        positions = self.states[:, :2]
        targets = self.routes.targets(positions, self.goals)  # the route's waypoint, or the goal
        backing = self.recovery.update(self.time, positions, self.metrics.arrived, targets, self.states[:, 2],
                                       self.fleet.min_turn_radii, (self.params.max_neighbours, self.params.sensing_range))
        goals = self.recovery.policy_goals(targets)  # an orbit's escape waypoint, or the target
        if self.recovery.params.detour:  # round the neighbours parked in the way (rlorca.detour)
            p, form = self.params, self.recovery.params.detour_round
            # Knotted agents (rlorca.recovery, "Knots") go round their knot too, in open space;
            # rl-orca only: a knot is a back-off's sequel, and only rl-orca backs off.
            knotted = self.recovery.knotted & ~(self.metrics.arrived | backing)
            if self.obstacles or self.method is not Method.RL_ORCA:
                knotted = np.zeros_like(knotted)
            goals = detour_goals(positions, goals, self.fleet.radii, self.velocities,
                                 ~(self.metrics.arrived | backing | knotted),
                                 p.max_neighbours, p.sensing_range, p.standing_speed, p.safety_margin,
                                 None if form == "standing" else self.metrics.arrived,
                                 priorities(self.scenario.seed, self.ids) if form == "priority" else None)
            for i in np.flatnonzero(knotted).tolist():  # round its knot and the parked ones, each its own walls
                walls = self.metrics.arrived.copy()
                walls[sorted(self.recovery.knot_members[i])] = True
                goals = detour_goals(positions, goals, self.fleet.radii, self.velocities, np.arange(len(positions)) == i,
                                     p.max_neighbours, p.sensing_range, p.standing_speed, p.safety_margin, walls)
        self.policy_goals = goals
        # Each agent's symmetry breaker, as its agent process computes it (rlorca.nudge).
        perturbation = nudges(self.scenario.seed, self.ids, self.tick) if self.params.nudge else None
        self.nudges = perturbation
        return decide_crowd(self.states, self.velocities, goals, self.metrics.arrived, backing, policy=self.policy,
                            method=self.method, bike=self.fleet, params=self.params, dt=self.dt,
                            obstacles=self.obstacles or None, nudges=perturbation)

    def advance(
        self,
        actions: np.ndarray,
        combined: np.ndarray | None = None,
        status: np.ndarray | None = None,
        backing: np.ndarray | None = None,
    ) -> TickRecord:
        """Move every vehicle one step under ``actions (N, 2)`` (physical) (the second
        phase of a tick) and return the tick's record; ``combined``, ``status`` and
        ``backing`` are only recorded (the networked world gets them from the agents)."""
        n = len(self.states)
        actions = np.asarray(actions, dtype=float).reshape(n, 2)
        self.states, self.velocities = self.fleet.step(self.states, actions, self.dt)
        self.tick += 1
        events = self.metrics.observe(self.tick, self.states, actions)
        return TickRecord(
            self.tick, self.time, self.states.copy(), self.velocities.copy(), actions.copy(),
            actions.copy() if combined is None else np.asarray(combined, dtype=float),
            np.zeros(n, dtype=np.int64) if status is None else np.asarray(status),
            events, None if backing is None else np.asarray(backing, dtype=bool),
        )

    def summary(self) -> dict[str, Any]:
        """Run-time metrics so far, with the final states (see :class:`RunMetrics`)."""
        out = {
            "ticks": self.tick,
            "sim_time": round(self.time, 6),
            "stop_reason": self.stop_reason,
        }
        out.update(self.metrics.summary())
        out["final_states"] = self.states.round(6).tolist()
        return out
