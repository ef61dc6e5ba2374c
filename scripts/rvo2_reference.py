"""RVO2 itself (the C++ library, through pyrvo) on a scenario of :mod:`rlorca.scenarios`.

The reference the table compares against: holonomic discs, whose velocity changes to
whatever ORCA picks in one step (no steering, no acceleration limit), on the same geometry
as the bicycles: the same starts (a ``circle`` agent starts moving at its start speed along
its heading), goals, radius and top speed, the same ``dt``, and the ORCA settings of
:class:`rlorca.decision.DecisionParams` (``time_horizon``, ``sensing_range`` as the
neighbour distance, ``max_neighbours``). RVO2 gets the exact radius: it has no
linearisation error to absorb, so no ``safety_margin``.

The preferred velocity is RVO2's examples' (``Blocks.cpp``, ``Circle.cpp``): straight at the
goal, at top speed beyond ``slow_radius`` and scaled down linearly inside it. With static
obstacles, RVO2 gets the same polygons (``add_obstacle``, ``process_obstacles``) and each
agent the same route as the bicycles (:mod:`rlorca.routes`): the preferred velocity points
at the route's current waypoint, slowing only near the goal, and an agent pushed out of
sight of its waypoint plans again (:class:`rlorca.routes.RouteFollower`). An agent that
has arrived (final, as in :class:`rlorca.metrics.RunMetrics`) gets preferred velocity 0 and
keeps running ORCA, so it still steps aside for the others. Method ``rvo2`` stops there,
like ``Circle.cpp``; ``rvo2-perturbed`` also adds ``Blocks.cpp``'s "perturb a little to avoid
deadlocks due to perfect symmetry": every tick, every preferred velocity gets a random
vector of length below ``perturbation`` (1e-4 m/s there), seeded by the scenario's seed.

:class:`Rvo2Run` mirrors :class:`rlorca.simulator.Simulator` (``step()`` until
``finished``, ``summary()``) and measures with the same :class:`RunMetrics`, fed with the
positions pyrvo reports. Headings and speeds are those of the velocity (a holonomic agent
has no body heading; at rest it keeps the last one). Steering and acceleration do not exist
here, so ``steer_rate`` and ``jerk`` are null (not applicable), and the log's actions are
null. The log's ``status`` says what ORCA did: 0 free (the preferred velocity was kept),
1 solved (ORCA changed it), 4 arrived.
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from rlorca.dynamics.bicycle import DT, BicycleParams, heading_velocity
from rlorca.decision import DecisionParams
from rlorca.metrics import Event, MetricParams, RunMetrics
from rlorca.routes import RouteFollower
from rlorca.safety import Status
from rlorca.scenarios import Scenario

METHODS = ("rvo2", "rvo2-perturbed")
BLOCKS_PERTURBATION = 1e-4  # [m/s] largest perturbation of RVO2's Blocks.cpp example
SMOOTHNESS_NOTE = "not applicable: holonomic agents have no steering or acceleration"
CHANGED_TOL = 1e-6  # [m/s] ORCA "changed" the preferred velocity when it moved it this much


def available() -> bool:
    """Whether pyrvo (RVO2's Python wrapper) can be imported."""
    try:
        import pyrvo  # noqa: F401
    except ImportError:
        return False
    return True


def pyrvo_version() -> str | None:
    from importlib import metadata

    try:
        return metadata.version("pyrvo")
    except metadata.PackageNotFoundError:
        return None


@dataclass(frozen=True)
class Rvo2Params:
    """The RVO2 agent defaults, derived from the rlorca parameters by :meth:`matching`."""

    neighbor_dist: float  #: [m] RVO2's neighborDist
    max_neighbors: int  #: RVO2's maxNeighbors
    time_horizon: float  #: [s] RVO2's timeHorizon
    time_horizon_obst: float  #: [s] RVO2's timeHorizonObst
    radius: float  #: [m]
    max_speed: float  #: [m/s]
    slow_radius: float = 1.0
    """[m] inside this distance of its goal the preferred speed shrinks linearly to 0."""
    perturbation: float = 0.0
    """[m/s] each tick, each preferred velocity gets a random vector shorter than this."""

    @classmethod
    def matching(cls, params: DecisionParams, bike: BicycleParams,
                 perturbation: float = 0.0) -> "Rvo2Params":
        return cls(params.sensing_range, int(params.max_neighbours), params.time_horizon,
                   getattr(params, "time_horizon_obst", params.time_horizon), bike.radius, bike.max_speed,
                   perturbation=perturbation)


def preferred_velocities(positions: np.ndarray, goals: np.ndarray, arrived: np.ndarray,
                         max_speed: float, slow_radius: float | np.ndarray) -> np.ndarray:
    """[m/s] ``(N, 2)``: towards the goal at ``max_speed * min(1, d / slow_radius)``; 0 for
    agents that have arrived."""
    to_goal = goals - positions
    dist = np.linalg.norm(to_goal, axis=1)
    speed = max_speed * np.minimum(1.0, dist / slow_radius)
    pref = to_goal * (speed / np.maximum(dist, 1e-12))[:, None]
    pref[arrived] = 0.0
    return pref


class Rvo2Run:
    """One scenario in pyrvo's RVOSimulator; ``step()`` until ``finished``."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        bike: BicycleParams = BicycleParams(),
        params: DecisionParams = DecisionParams(),
        metric_params: MetricParams = MetricParams(),
        dt: float = DT,
        perturbation: float = 0.0,
        radii=None,
        turn_radii=None,
    ) -> None:
        """``radii (N,)`` [m]: each agent's disc (None: ``bike.radius`` for all); ``turn_radii (N,)``
        [m]: how tight the robots these discs stand for turn, for their routes' corners (None:
        ``bike``'s), so that the discs follow the routes the robots would."""
        import pyrvo

        self.scenario = scenario
        self.bike = bike
        self.params = params
        self.rvo = Rvo2Params.matching(params, bike, perturbation)
        self.rng = np.random.default_rng(scenario.seed)
        self.dt = dt
        self.goals = np.array(scenario.goals, dtype=float)
        self.states = np.array(scenario.starts, dtype=float)
        self.velocities = heading_velocity(self.states)
        self.sim = pyrvo.RVOSimulator()
        self.sim.set_time_step(dt)
        r = self.rvo
        self.sim.set_agent_defaults(r.neighbor_dist, r.max_neighbors, r.time_horizon,
                                    r.time_horizon_obst, r.radius, r.max_speed)
        for polygon in scenario.obstacles:
            self.sim.add_obstacle([(float(x), float(y)) for x, y in polygon.vertices])
        self.sim.process_obstacles()
        self.radii = np.full(len(self.states), float(r.radius)) if radii is None else np.asarray(radii, dtype=float)
        for (x, y), (vx, vy), radius in zip(self.states[:, :2], self.velocities, self.radii):
            i = self.sim.add_agent((float(x), float(y)))
            self.sim.set_agent_velocity(i, (float(vx), float(vy)))
            if radii is not None:
                self.sim.set_agent_radius(i, float(radius))
        self.map = scenario.obstacle_map
        self.routes = RouteFollower(self.map, self.radii, turn_radii=bike.min_turn_radius if turn_radii is None
                                     else turn_radii)  # planned on the first step, as the robots'
        self.metrics = RunMetrics(self.states, self.goals, self.radii, bike.max_speed, dt,
                                  metric_params, obstacles=self.map)
        self.tick = 0
        self.max_ticks = int(round(scenario.max_time / dt))

    @property
    def time(self) -> float:
        """[s] simulated time."""
        return self.tick * self.dt

    @property
    def stop_reason(self) -> str | None:
        """The simulator's rules: "arrived", "deadlock", "max_time"; None while running."""
        return self.metrics.stop_reason(self.max_ticks)

    @property
    def finished(self) -> bool:
        return self.stop_reason is not None

    def positions(self) -> np.ndarray:
        """[m] ``(N, 2)`` where pyrvo has the agents now."""
        n = self.sim.get_num_agents()
        return np.array([self.sim.get_agent_position(i).to_tuple() for i in range(n)])

    def pyrvo_velocities(self) -> np.ndarray:
        """[m/s] ``(N, 2)`` pyrvo's current agent velocities."""
        n = self.sim.get_num_agents()
        return np.array([self.sim.get_agent_velocity(i).to_tuple() for i in range(n)])

    def step(self) -> tuple[np.ndarray, list[Event]]:
        """Set every preferred velocity, let RVO2 step, measure; returns the log's status
        codes ``(N,)`` and the step's events."""
        arrived = self.metrics.arrived.copy()
        targets = self.routes.targets(self.states[:, :2], self.goals)  # as far off as the route is long
        slow = np.full(len(targets), self.rvo.slow_radius)
        pref = preferred_velocities(self.states[:, :2], targets, arrived, self.rvo.max_speed, slow)
        if self.rvo.perturbation > 0:
            angle = self.rng.uniform(0.0, 2.0 * np.pi, len(pref))
            length = self.rng.uniform(0.0, self.rvo.perturbation, len(pref))
            pref += length[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        for i, (vx, vy) in enumerate(pref):
            self.sim.set_agent_pref_velocity(i, (float(vx), float(vy)))
        self.sim.do_step()
        self.tick += 1
        velocities = self.pyrvo_velocities()
        speed = np.linalg.norm(velocities, axis=1)
        heading = np.where(speed > 0, np.arctan2(velocities[:, 1], velocities[:, 0]),
                           self.states[:, 2])
        self.states = np.column_stack([self.positions(), heading, speed])
        self.velocities = velocities
        changed = np.linalg.norm(velocities - pref, axis=1) > CHANGED_TOL
        status = np.where(changed, Status.SOLVED, Status.FREE).astype(np.int8)
        status[arrived] = Status.ARRIVED
        events = self.metrics.observe(self.tick, self.states, np.zeros((len(pref), 2)))
        return status, events

    def summary(self) -> dict[str, Any]:
        """Like :meth:`rlorca.simulator.Simulator.summary`; smoothness is null here."""
        out = {"ticks": self.tick, "sim_time": round(self.time, 6),
               "stop_reason": self.stop_reason}
        out.update(self.metrics.summary())
        out["steer_rate"] = None
        out["jerk"] = None
        out["smoothness"] = SMOOTHNESS_NOTE
        out["final_states"] = self.states.round(6).tolist()
        return out


def run_rvo2(scenario: Scenario, run_dir: Path, *, run_id: str, method: str = "rvo2",
             params: DecisionParams = DecisionParams(), radii=None, turn_radii=None) -> dict[str, Any]:
    """Run ``scenario`` with RVO2 (``method`` one of :data:`METHODS`) to its end, writing a
    swarm run directory (summary.json and trajectory.mcap, so ``swarm plot`` draws it);
    returns the summary."""
    from swarm import __version__ as swarm_version
    from swarm.evaluation import EVAL_CLOCK
    from swarm.rundir import build_summary, write_summary
    from swarm.runlog import LOG_FILE, RunLogWriter

    import rlorca

    if method not in METHODS:
        raise ValueError(f"unknown RVO2 method {method!r}; choose one of {', '.join(METHODS)}")
    start = time.monotonic()
    perturbation = BLOCKS_PERTURBATION if method == "rvo2-perturbed" else 0.0
    run = Rvo2Run(scenario, params=params, perturbation=perturbation, radii=radii, turn_radii=turn_radii)
    described = {
        "run_id": run_id, "scenario": scenario.name, "method": method,
        "agents": scenario.agents, "seed": scenario.seed, "clock": EVAL_CLOCK,
        "started_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "spacing": scenario.spacing, "max_time": scenario.max_time, "dt": run.dt,
        "radius": float(run.radii.max()), "radii": run.radii.tolist(), "policy": None, "policy_sha256": None,
        "params": {"rvo2": asdict(run.rvo), "decision": asdict(run.params),
                   "metrics": asdict(run.metrics.params)},
        "versions": {"swarm": swarm_version, "rlorca": rlorca.__version__,
                     "numpy": np.__version__, "python": platform.python_version(),
                     "pyrvo": pyrvo_version()},
    }
    keys = ("run_id", "scenario", "method", "agents", "seed", "dt", "radius", "max_time")
    message = {key: described[key] for key in keys}
    message["starts"] = scenario.starts.tolist()
    message["goals"] = scenario.goals.tolist()
    message["obstacles"] = [p.to_list() for p in scenario.obstacles]
    message["params"] = {k: v for k, v in described.items() if k not in keys}
    nothing = np.full((scenario.agents, 2), math.nan)  # no steering, no acceleration
    with RunLogWriter(Path(run_dir) / LOG_FILE, message) as log:
        while not run.finished:
            status, events = run.step()
            log.write_tick(run.tick, run.time, run.states, run.velocities, nothing, nothing,
                           status, events)
    summary = build_summary(described, run.summary(), wall_time=time.monotonic() - start)
    write_summary(run_dir, summary)
    return summary
