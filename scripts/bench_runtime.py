#!/usr/bin/env python3
"""Benchmark: the networked realtime runtime (``swarm launch``) with N agent processes.

For each N, ``swarm launch --scenario random --agents N --clock realtime --headless`` runs
for ``--seconds`` simulated seconds (20 Hz wall clock), first with ``--echo-agents`` (agents
that answer every view with a brake without deciding: the floor every figure is compared
with; ``--no-echo`` skips it), then with the real agents. The ``random`` scenario's square has
side ``spacing * 2 r * sqrt(N)`` (4 diameters per agent by default), so density is the same
at every N. While it runs, every part's CPU time, RSS and bytes read are sampled from
``/proc`` (``stat`` utime+stime, ``status`` VmRSS; ``smaps_rollup`` Pss once mid-run), and
each agent's TCP bytes to and from the router twice with ``ss``; a Zenoh client on the run's router timestamps each agent's liveliness token to
measure start-up (exec of the process to its token seen). The world's ``summary.json``
gives the per-tick latency (the world starting to publish the views -> the last action of
that tick received), deadline misses, late actions, world overruns and view bytes per agent
per second. Beside the runs, the view sizes from the start positions alone (``--sweep``)
and over an in-process run of the same scenario (``--run-views``). Writes
``docs/runtime.md``, keeping its hand-written part (from the line HAND_WRITTEN on).

    python scripts/bench_runtime.py [--agents 20 50 100 150 200] [--seconds 15]

Before each run it waits (up to ``--load-wait`` s) for the 1-minute load average to drop
below ``--max-load`` and records the load and the CPU other processes used during the run.
Every process it started is stopped on exit or Ctrl-C; leftovers are looked for with ``ps``.

The work is done by the package ``scripts/runtime_bench/`` (sampler, runner, analysis, and
the report with its prose template); this file is the command line.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # swarm and rlorca of this checkout
sys.path.insert(0, str(Path(__file__).resolve().parent))  # runtime_bench

from runtime_bench import DOC  # noqa: E402
from runtime_bench.analysis import fmt, view_size  # noqa: E402
from runtime_bench.report import render  # noqa: E402
from runtime_bench.runner import code_state, machine_facts, run_one, run_views, view_sweep  # noqa: E402
from runtime_bench.sampler import log  # noqa: E402


def measure(n: int, args: argparse.Namespace, base: Path, echo: bool) -> dict[str, Any]:
    """One N (echo agents or real ones), run again while others loaded the machine too much."""
    what = f"N={n}{' echo' if echo else ''}"
    t0 = time.monotonic()
    r = run_one(n, args, base, echo=echo)
    tried = [r]
    while (not r["failed"] and (r.get("others_cpu") or 0) > args.max_others
           and len(tried) <= args.reruns):
        log(f"{what}: other processes used {r['others_cpu']:.0f} % of a core during the run; "
            "running it again")
        again = run_one(n, args, base, attempt=len(tried) + 1, echo=echo)
        tried.append(again)
        if not again["failed"] and (again.get("others_cpu") or 0) < r["others_cpu"]:
            r = again
    r["others_by_attempt"] = [None if t["failed"] else t.get("others_cpu") for t in tried]
    if r["failed"]:
        log(f"{what}: FAILED (launch status {r['launch_status']}) after {time.monotonic() - t0:.0f} s")
    else:
        log(f"{what}: p50 {r['p50']} ms, p99 {r['p99']} ms, max {r['max']} ms, "
            f"{r['deadline_misses']} misses, {r['late_actions']} late, {r['world_overruns']} overruns, "
            f"CPU/agent {fmt(r['cpu_mean'], '.2f')} % ({fmt(r['cpu_ms_per_tick'], '.3f')} ms/tick), "
            f"world {r['world_cpu']} %, RSS/agent {fmt(r['rss_median_mb'])} MB, {r['view_bytes']} B/agent/s "
            f"({time.monotonic() - t0:.0f} s)")
    return r


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="*", default=[20, 50, 100, 150, 200],
                        help="N of the runs (default 20 50 100 150 200: every target; none: only the tables "
                             "from geometry and in process, e.g. --agents --sweep 20 100 --run-views for "
                             "answer() to fresh and old views, with --no-write)")
    parser.add_argument("--seconds", type=float, default=15.0, help="simulated seconds per run (--max-time)")
    parser.add_argument("--scenario", default="random")
    parser.add_argument("--method", default="rl-orca")
    parser.add_argument("--diagnostics", choices=("off", "summary", "full"),
                        help="the launches' --diagnostics (default: launch's own, summary)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--join-timeout", type=float, default=600.0,
                        help="the world's --join-timeout [s] (default 600: 200 processes start slowly on 2 cores)")
    parser.add_argument("--sample-interval", type=float, default=1.0, help="[s] between /proc samples")
    parser.add_argument("--max-load", type=float, default=0.5)
    parser.add_argument("--load-wait", type=float, default=60.0, help="[s] at most, for the load to drop")
    parser.add_argument("--max-busy", type=float, default=25.0,
                        help="[%% of a core] then wait for the machine to be less busy than this over 2 s")
    parser.add_argument("--busy-wait", type=float, default=120.0, help="[s] at most, for that")
    parser.add_argument("--max-others", type=float, default=25.0,
                        help="[%% of a core] rerun an N if other processes used more than this during it")
    parser.add_argument("--reruns", type=int, default=2, help="at most this many reruns per N (default 2)")
    parser.add_argument("--sweep", type=int, nargs="*", default=[20, 50, 100, 200, 500, 1000, 2000],
                        help="N of the view-size table from geometry alone (none: skip it)")
    parser.add_argument("--run-views", type=int, nargs="*", default=[20, 50, 100, 200],
                        help="N of the view-size table over an in-process run (none: skip it)")
    parser.add_argument("--no-echo", action="store_true",
                        help="skip the echo floor (by default each N runs first with echo agents, which "
                             "answer every view with a brake without deciding, then with real ones)")
    parser.add_argument("--keep", type=Path, help="keep the run directories here")
    parser.add_argument("--no-write", action="store_true", help="print, do not write docs/runtime.md")
    parser.add_argument("--render-from", type=Path, metavar="RESULTS.json",
                        help="write the document again from the results.json that --keep kept; run nothing")
    args = parser.parse_args()
    if args.render_from is not None:
        saved = json.loads(args.render_from.read_text())
        text = render(saved["results"], saved["sweep"], argparse.Namespace(**saved["args"]),
                      saved["facts"], saved["started"], tuple(saved["code"]), saved.get("run_views"),
                      saved.get("view_size"))
        print(text)
        if not args.no_write:
            DOC.write_text(with_hand_written(text))
        return 0

    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even if started with SIGINT ignored
    started = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    base = Path(tempfile.mkdtemp(prefix="bench_runtime.")) if args.keep is None else args.keep
    base.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    sweep: list[dict[str, Any]] = []
    views: list[dict[str, Any]] = []
    code_before = code_state()
    try:
        sweep = view_sweep(args.sweep, args.seed) if args.sweep else []
        views = run_views(args.run_views, args.seed, args.seconds) if args.run_views else []
        for n in args.agents:
            for echo in ((False,) if args.no_echo else (True, False)):
                results.append(measure(n, args, base, echo))
    except KeyboardInterrupt:
        log("interrupted; every process of the run has been stopped")
        return 130
    finally:
        saved = {"started": started, "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
                 "facts": machine_facts(), "sweep": sweep, "run_views": views, "code": [code_before, code_state()],
                 "view_size": list(view_size()), "results": results}
        (base / "results.json").write_text(json.dumps(saved, indent=1, default=str))
        if args.keep is None:
            shutil.rmtree(base, ignore_errors=True)
        else:
            log(f"run directories and results.json kept in {base}")
    text = render(results, sweep, args, saved["facts"], started, tuple(saved["code"]), views, saved["view_size"])
    print(text)
    if not args.no_write:
        DOC.write_text(with_hand_written(text))
        log(f"wrote {DOC}")
    return 0


HAND_WRITTEN = "<!-- Below: written by hand, kept when scripts/bench_runtime.py rewrites this page. -->"


def with_hand_written(text: str) -> str:
    """``text`` followed by the hand-written part of the page it replaces (from the line
    HAND_WRITTEN on), if it has one."""
    old = DOC.read_text() if DOC.exists() else ""
    at = old.find(HAND_WRITTEN)
    return text if at < 0 else text.rstrip("\n") + "\n\n" + old[at:]


if __name__ == "__main__":
    sys.exit(main())

