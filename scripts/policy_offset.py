#!/usr/bin/env python3
"""The angle at which a shipped policy holds a far goal: one agent alone on an empty plane.

    python scripts/policy_offset.py [--dynamics bicycle unicycle double-integrator]

For each robot model, one agent starts at rest at the origin heading along +x with its goal
on the x axis 5, 10, 20 and 40 m away, and drives under its shipped policy (`rl-orca`, the
in-process simulator, as `swarm eval` runs it). Printed per model and distance: the goal's
bearing from the agent's heading [rad] (positive: the goal is to its left) and its speed,
at 2, 4 and 6 s, while the goal is still more than 2 m off. docs/obstacles.md ("Liveness")
says why this matters for routes: an agent that holds its waypoint at a steady angle to its
left drives that much to the right of the leg it follows.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rlorca.scenarios import Scenario  # noqa: E402
from rlorca.simulator import Simulator  # noqa: E402
from swarm.options import fleet_models, resolve_policy  # noqa: E402

DISTANCES = (5.0, 10.0, 20.0, 40.0)  # [m]
TIMES = (2.0, 4.0, 6.0)  # [s]


def bearings(dynamics: str, distance: float) -> list[tuple[float, float, float]]:
    """``(time, bearing, speed)`` at each of :data:`TIMES` while the goal is over 2 m away."""
    model = fleet_models(1, dynamics, None, 0)[0]
    policy = resolve_policy("rl-orca", None, [dynamics])
    scenario = Scenario("alone", np.array([[0.0, 0.0, 0.0, 0.0]]), np.array([[distance, 0.0]]), 60.0, 1.0, 0)
    sim = Simulator(scenario, policy=policy.decider, bike=model)
    out = []
    while sim.time < max(TIMES) - 1e-9 and not sim.finished:
        sim.step()
        x, y, heading, speed = sim.states[0]
        if any(abs(sim.time - t) < 1e-6 for t in TIMES) and math.hypot(distance - x, y) > 2.0:
            bearing = (math.atan2(-y, distance - x) - heading + math.pi) % (2 * math.pi) - math.pi
            out.append((sim.time, bearing, float(speed)))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dynamics", nargs="+", default=["bicycle", "unicycle", "double-integrator"],
                        choices=("bicycle", "unicycle", "double-integrator"), help="robot models (default: all)")
    args = parser.parse_args(argv)
    print("| model | goal [m] | bearing of the goal at 2 / 4 / 6 s [rad] | speed [m/s] |")
    print("| --- | ---: | --- | --- |")
    for dynamics in args.dynamics:
        for distance in DISTANCES:
            rows = bearings(dynamics, distance)
            print(f"| {dynamics} | {distance:g} | {' / '.join(f'{b:+.2f}' for _, b, _ in rows)} | "
                  f"{' / '.join(f'{v:.2f}' for _, _, v in rows)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
