#!/usr/bin/env python3
"""Benchmark: the in-process simulator's cost per tick against RVO2's, on the same crowds.

For each N, one ``random`` crowd at the default spacing (4 diameters per agent, so density is
the same at every N) runs in two simulators side by side, tick for tick: rl-orca
(``--method``, the shipped policy) in :class:`rlorca.simulator.Simulator`, everything of a
tick counted (the neighbour search, N decisions, the step, the metrics), and RVO2 itself
(pyrvo, ``scripts/rvo2_reference.py``: the same starts, goals, radius, top speed, time
horizon, neighbour distance and count) of which only ``do_step`` is counted. The two take
turns tick by tick, so both see the same load on the machine; after ``--warmup`` ticks,
``--ticks`` are timed one by one. Reports the medians of wall and CPU time, their ratios,
p99, where rl-orca's CPU time goes (``decide``: neighbours and decisions; ``advance``: the
step and the metrics) and the share of agents whose combined action needed the QP, and
writes docs/benchmarks.md (section "simulator"). Real time is 50 ms per tick.

The default window (ticks 20 to 80) comes before anyone arrives. Later, agents park at their
goals and those still driving route round them (:mod:`rlorca.detour`), which the early window
does not show: ``--warmup 600`` times ticks 600 to 660, where about 7 % of a 1000-agent crowd has
parked (the table's "parked" column counts them and "detours CPU" times the detours alone), and
writes its own section ("simulator-<method>-from-600") beside the first.

    python scripts/bench_simulator.py [--agents 100 1000 10000] [--ticks 60] [--warmup 20]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = Path(__file__).resolve().parent
for _path in (str(ROOT), str(SCRIPTS)):
    if _path not in sys.path:
        sys.path.insert(0, _path)

from benchdoc import update_section  # noqa: E402
import rlorca.simulator  # noqa: E402
from rlorca import Simulator, Status, load_policy, make_scenario  # noqa: E402
from rlorca.decision import KERNEL_PROBLEM  # noqa: E402

REAL_TIME = 50.0  # [ms] one tick of simulated time
DEFAULT_WARMUP = 20  # [ticks] before the default window; any other writes a section of its own


def _ms(seconds: list[float]) -> np.ndarray:
    return np.array(seconds) * 1000.0


def measure(n: int, ticks: int, warmup: int, policy, method: str, rvo2: bool) -> dict:
    scenario = make_scenario("random", agents=n, seed=1)
    sim = Simulator(scenario, policy=policy, method=method)
    ref = None
    if rvo2:
        from rvo2_reference import Rvo2Run

        ref = Rvo2Run(scenario)
    ours, cpu, decide, advance, theirs, theirs_cpu, solved, relaxed = [], [], [], [], [], [], [], []
    parked, detours = [], []
    for tick in range(warmup + ticks):
        spent.clear()
        c0, t0 = time.process_time(), time.perf_counter()
        decision = sim.decide()
        c1 = time.process_time()
        sim.advance(decision.actions, decision.combined, decision.status, decision.backing)
        t2, c2 = time.perf_counter(), time.process_time()
        rvo_step = _timed_rvo2_step(ref) if ref is not None else None
        if tick >= warmup:
            ours.append(t2 - t0)
            cpu.append(c2 - c0)
            decide.append(c1 - c0)
            advance.append(c2 - c1)
            if rvo_step is not None:
                theirs.append(rvo_step[0])
                theirs_cpu.append(rvo_step[1])
            solved.append(np.isin(decision.status, (Status.SOLVED, Status.RELAXED, Status.FALLBACK)).mean())
            relaxed.append(int(np.count_nonzero(decision.status == Status.RELAXED)))
            parked.append(int(np.count_nonzero(sim.metrics.arrived)))
            detours.append(sum(spent))
    row = {"n": n, "median": float(np.median(_ms(ours))), "p99": float(np.percentile(_ms(ours), 99)),
           "cpu": float(np.median(_ms(cpu))), "decide": float(np.median(_ms(decide))),
           "parked": (min(parked), max(parked)), "detours": float(np.median(_ms(detours))),
           "advance": float(np.median(_ms(advance))), "qp_share": float(np.mean(solved)),
           "relaxed": float(np.mean(relaxed)), "rvo2": None, "rvo2_cpu": None, "ratio": None, "cpu_ratio": None}
    if theirs:
        row["rvo2"], row["rvo2_cpu"] = float(np.median(_ms(theirs))), float(np.median(_ms(theirs_cpu)))
        row["ratio"] = row["median"] / row["rvo2"]
        row["cpu_ratio"] = row["cpu"] / row["rvo2_cpu"] if row["rvo2_cpu"] > 0 else None
    return row


spent: list[float] = []  # [s] CPU time of the detours in the tick under way


def _timed(detour_goals):
    """``detour_goals`` (rlorca.detour's, as the simulator calls it) with its CPU time put in
    ``spent``."""

    def timed(*args, **kwargs):
        c0 = time.process_time()
        try:
            return detour_goals(*args, **kwargs)
        finally:
            spent.append(time.process_time() - c0)

    return timed


def _timed_rvo2_step(ref) -> tuple[float, float]:
    """One tick of :class:`Rvo2Run` with ``do_step`` alone timed: (wall, CPU) [s]."""
    inner = ref.sim
    spent = []

    class Timed:
        def __getattr__(self, name):
            return getattr(inner, name)

        def do_step(self):
            c0, t0 = time.process_time(), time.perf_counter()
            inner.do_step()
            spent.append((time.perf_counter() - t0, time.process_time() - c0))

    ref.sim = Timed()
    try:
        ref.step()
    finally:
        ref.sim = inner
    return spent[0]


def render(rows: list[dict], args, rvo2: bool, load: tuple[float, float]) -> str:
    agents = " ".join(str(n) for n in args.agents)
    lines = [
        f"Command: `python scripts/bench_simulator.py --agents {agents} --ticks {args.ticks} --warmup {args.warmup} "
        f"--method {args.method}`",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}; one thread"
        + ("" if KERNEL_PROBLEM is None else f"; the numpy reference decided ({KERNEL_PROBLEM})")
        + f"; load average {load[0]:.1f} at the start, {load[1]:.1f} at the end (a shared machine: more than the "
        f"{os.cpu_count()} cores means every time here is inflated, the wall times most).",
        "",
        "`random` crowd, 4 diameters of spacing per agent (constant density), seed 1; "
        f"{args.warmup} warm-up ticks, then {args.ticks} timed ticks (ticks {args.warmup} to {args.warmup + args.ticks}), "
        "rl-orca and RVO2 taking turns tick by tick. "
        "rl-orca counts the whole tick (neighbours, decisions, step, metrics; `decide` and `advance` split its CPU "
        "time; `detours CPU` is the part of `decide` spent routing round agents parked at their goals, "
        "`rlorca.detour`); RVO2 counts `do_step` alone. Wall time [ms] first, then the CPU time of the process [ms] "
        "(what a shared machine's load inflates least), and rl-orca over RVO2 in each; `parked`: how many of "
        "rl-orca's agents had arrived, at the window's start and end.",
        "",
        "| agents | parked | rl-orca wall | p99 | RVO2 wall | wall ratio | rl-orca CPU | decide CPU | detours CPU "
        "| advance CPU | RVO2 CPU | CPU ratio | needing the QP | relaxed QPs a tick | real-time factor (wall) |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        def num(key, unit=""):
            return "n/a" if r[key] is None else f"{r[key]:.{1 if unit else 2}f}{unit}"

        low, high = r["parked"]
        lines.append(f"| {r['n']} | {low if low == high else f'{low}-{high}'} | {r['median']:.2f} | {r['p99']:.2f} | "
                     f"{num('rvo2')} | {num('ratio', 'x')} | "
                     f"{r['cpu']:.2f} | {r['decide']:.2f} | {r['detours']:.2f} | {r['advance']:.2f} | {num('rvo2_cpu')} | "
                     f"{num('cpu_ratio', 'x')} | {100 * r['qp_share']:.1f} % | {r['relaxed']:.1f} | "
                     f"{REAL_TIME / r['median']:.1f}x |")
    lines += ["", "Targets: 1000 agents in at most 2 times RVO2's time; 10,000 agents under 100 ms a tick on one "
              "core (stretch: 50 ms, real time). Each verdict below is given for CPU time and for wall time; on a "
              "machine loaded beyond its cores the wall time also counts the others' work."]

    def verdict(value, limit):
        return "met" if value <= limit else "missed"

    for r in rows:
        if r["n"] == 1000 and r["cpu_ratio"] is not None:
            lines.append(f"At 1000: {r['cpu_ratio']:.2f} times RVO2's CPU time ({verdict(r['cpu_ratio'], 2.0)}), "
                         f"{r['ratio']:.2f} times its wall time ({verdict(r['ratio'], 2.0)}).")
        if r["n"] == 10000:
            lines.append(f"At 10,000: median {r['cpu']:.1f} ms CPU (under 100: {verdict(r['cpu'], 100)}; under 50: "
                         f"{verdict(r['cpu'], 50)}), {r['median']:.1f} ms wall (under 100: "
                         f"{verdict(r['median'], 100)}; under 50: {verdict(r['median'], 50)}).")
    if not rvo2:
        lines.append("RVO2 not measured: pyrvo is not installed.")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[100, 1000, 10000])
    parser.add_argument("--ticks", type=int, default=60)
    parser.add_argument("--warmup", type=int, default=DEFAULT_WARMUP,
                        help="untimed ticks before the window (600: a window with agents parked, its own section)")
    parser.add_argument("--method", default="rl-orca", choices=("rl-orca", "rl", "orca"))
    parser.add_argument("--policy", default=None)
    parser.add_argument("--no-rvo2", action="store_true", help="time rl-orca alone")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    if min(args.agents) < 1 or args.ticks < 1 or args.warmup < 0:
        parser.error("--agents and --ticks must be positive, --warmup at least 0")
    from rvo2_reference import available

    rvo2 = available() and not args.no_rvo2
    rlorca.simulator.detour_goals = _timed(rlorca.simulator.detour_goals)  # to time the detours apart
    policy = load_policy(args.policy) if args.method != "orca" else None
    load_start = os.getloadavg()[0]
    rows = []
    for n in args.agents:
        row = measure(n, args.ticks, args.warmup, policy, args.method, rvo2)
        rows.append(row)
        rvo = "" if row["rvo2"] is None else (f"  RVO2 {row['rvo2']:7.2f} ms  ratio {row['ratio']:4.1f}"
                                              f" (CPU {row['cpu']:.2f} / {row['rvo2_cpu']:.2f} ms)")
        print(f"N={n:5d}  parked {row['parked'][1]:4d}  median {row['median']:7.2f} ms (CPU: decide {row['decide']:.2f}, "
              f"detours {row['detours']:.2f}, advance {row['advance']:.2f})"
              f"  p99 {row['p99']:7.2f} ms{rvo}", flush=True)
    text = render(rows, args, rvo2, (load_start, os.getloadavg()[0]))
    print(text)
    if not args.no_write:
        key, title = f"simulator-{args.method}", f"In-process simulator against RVO2, cost per tick ({args.method})"
        if args.warmup != DEFAULT_WARMUP:
            key += f"-from-{args.warmup}"
            title = (f"In-process simulator against RVO2, ticks {args.warmup} to {args.warmup + args.ticks}, "
                     f"agents parked ({args.method})")
        update_section(ROOT / "docs" / "benchmarks.md", key, title, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
