#!/usr/bin/env python3
"""Micro-benchmark: one agent's decision with static obstacles in range, against the same
decision without them.

The inputs are real ones: the script runs RVO2's ``blocks`` (100 agents, four blocks) with
the shipped policy in the in-process simulator and, every few ticks, takes the agents that
have at least one obstacle edge in range (:meth:`rlorca.obstacles.ObstacleMap.edges_in_range`,
RVO2's obstacle neighbours). Each is decided twice by :func:`rlorca.decision.decide`, as an
agent process decides, aiming at its route's waypoint: once with the map (its obstacle
half-planes first, then its neighbours') and once without; the agent's route step (which
waypoint to aim at, :class:`rlorca.routes.RouteFollower`) is timed apart and counted with
the map, since an agent process pays it every tick: each agent's own follower, stepped
every tick of the run up to the sample as an agent process steps it, timed on its step at
the sample. Each sample is timed three times and the fastest
of each step kept (on a shared machine, being descheduled only ever adds time). Timed with ``time.perf_counter_ns``; writes docs/benchmarks.md (section
"decision-obstacles").

    python scripts/bench_obstacles.py [--samples 3000] [--no-write]
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rlorca import DecisionParams, Simulator, decide, load_policy, make_scenario  # noqa: E402
from rlorca.obstacles import default_obstacle_range  # noqa: E402
from rlorca.routes import RouteFollower  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchdoc import update_section  # noqa: E402


REPEATS = 3  # each sample timed this many times, the fastest kept


def snapshot(follower: RouteFollower) -> RouteFollower:
    """A copy of one agent's route follower as it is now (the planner and its graphs shared)."""
    copy = RouteFollower.__new__(RouteFollower)
    copy.__dict__.update({k: (v.copy() if isinstance(v, (np.ndarray, list)) else v)
                          for k, v in follower.__dict__.items()})
    return copy


def collect(policy, samples: int, every: int = 5) -> tuple[list[tuple], object]:
    """Decision inputs of agents with an obstacle edge in range, from the blocks crowd, each
    with a copy of its own route follower as it stood then: every agent keeps one and steps
    it every tick, as an agent process does (so the sight test's cache is as warm as there)."""
    sim = Simulator(make_scenario("blocks"), policy=policy)
    params, radius = sim.params, float(sim.fleet.radii[0]) + sim.params.safety_margin
    reach = default_obstacle_range(params.time_horizon_obst, float(sim.fleet.max_speeds[0]), radius)
    own = [RouteFollower(sim.obstacles, float(sim.fleet.radii[i]), turn_radii=float(sim.fleet.min_turn_radii[i])) for i in range(len(sim.states))]
    cases: list[tuple] = []
    while len(cases) < samples and not sim.finished:
        pos = sim.states[:, :2]
        if sim.tick % every == 0:
            dist = np.linalg.norm(pos[:, None] - pos[None], axis=2)
            for i in np.flatnonzero(~sim.metrics.arrived):
                if not sim.obstacles.edges_in_range(pos[i], reach):
                    continue
                others = np.flatnonzero((dist[i] < params.sensing_range) & (np.arange(len(pos)) != i))
                cases.append((sim.states[i].copy(), sim.velocities[i].copy(), sim.goals[i].copy(),
                              pos[others].copy(), sim.velocities[others].copy(), snapshot(own[i])))
        for i in np.flatnonzero(~sim.metrics.arrived):
            own[i].targets(pos[i, None], sim.goals[i, None])
        sim.step()
    return cases[:samples], sim.obstacles


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=3000)
    parser.add_argument("--no-write", action="store_true", help="print only; leave docs/ alone")
    args = parser.parse_args()
    policy = load_policy()
    params = DecisionParams()
    load_before = os.getloadavg()[0]
    cases, obstacles = collect(policy, args.samples)
    followers = [c[5] for c in cases]
    targets = [snapshot(followers[k]).targets(c[0][None, :2], c[2][None])[0] for k, c in enumerate(cases)]

    def route_step(k, follower):
        state, _, goal, _, _, _ = cases[k]
        return follower.targets(state[None, :2], goal[None])[0]

    def with_map(k):
        state, velocity, _, nbr_p, nbr_v, _ = cases[k]
        return decide(state, velocity, targets[k], nbr_p, nbr_v, policy=policy, params=params, obstacles=obstacles)

    def without(k):
        state, velocity, _, nbr_p, nbr_v, _ = cases[k]
        return decide(state, velocity, targets[k], nbr_p, nbr_v, policy=policy, params=params)

    for k in range(min(200, len(cases))):  # warm up caches and the allocator (not the followers: each steps once)
        with_map(k), without(k)
    timed = {"with": [], "without": [], "route": []}
    lines_in = []
    gc.disable()
    for k in range(len(cases)):  # interleaved, so a busy spell on the machine hits all alike
        fresh = [snapshot(followers[k]) for _ in range(REPEATS)]  # the route step changes its follower
        best = [np.inf, np.inf, np.inf]
        for follower in fresh:  # the fastest of a few: a busy machine only ever adds time
            t0 = time.perf_counter_ns()
            route_step(k, follower)
            t1 = time.perf_counter_ns()
            d = with_map(k)
            t2 = time.perf_counter_ns()
            without(k)
            t3 = time.perf_counter_ns()
            best = [min(best[0], t1 - t0), min(best[1], t2 - t1), min(best[2], t3 - t2)]
        timed["route"].append(best[0] / 1000.0)
        timed["with"].append(best[1] / 1000.0)
        timed["without"].append(best[2] / 1000.0)
        lines_in.append(d.obstacle_lines)
    gc.enable()
    with_us, without_us, route_us = np.array(timed["with"]), np.array(timed["without"]), np.array(timed["route"])
    total = with_us + route_us
    ratio = float(np.median(total) / np.median(without_us))
    lines = [
        f"Command: `python scripts/bench_obstacles.py --samples {args.samples}`",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}; one thread. 1-minute load average "
        f"{load_before:.1f} at the start, {os.getloadavg()[0]:.1f} at the end.",
        "",
        f"Samples: {len(cases)} decisions (each timed {REPEATS} times, the fastest kept) of `blocks` agents (rl-orca, shipped policy) with an obstacle edge in "
        f"range, every 5th tick; each aiming at its route's waypoint, decided with the map and without it, and "
        f"its route step (which waypoint, and whether it is still in sight: its own follower, stepped every tick "
        f"before) timed apart. Obstacle half-planes per decision: median "
        f"{np.median(lines_in):.0f}, max {np.max(lines_in)}.",
        "",
        "| step | median [us] | p99 [us] |",
        "| --- | ---: | ---: |",
        f"| decision without the map | {np.median(without_us):.0f} | {np.percentile(without_us, 99):.0f} |",
        f"| decision with the map | {np.median(with_us):.0f} | {np.percentile(with_us, 99):.0f} |",
        f"| route step | {np.median(route_us):.1f} | {np.percentile(route_us, 99):.0f} |",
        f"| decision with the map and the route step | {np.median(total):.0f} | {np.percentile(total, 99):.0f} |",
        "",
        f"Target: with obstacles in range, within 1.5 times the cost without. Median ratio {ratio:.2f}: "
        + ("met." if ratio <= 1.5 else f"missed ({ratio / 1.5:.2f}x over)."),
    ]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        update_section(ROOT / "docs" / "benchmarks.md", "decision-obstacles",
                       "One agent's decision with static obstacles in range", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
