"""docs/runtime.md from the figures: the prose is ``template.md`` (sections filled in with
:class:`string.Template`), the tables are built here from the results, one function each."""

from __future__ import annotations

import argparse
import string
import subprocess
from pathlib import Path
from typing import Any

from runtime_bench import PERIOD, ROOT
from runtime_bench.analysis import V2_VIEW_SIZE, attempts, fmt, verdicts
from runtime_bench.runner import OLD_VIEW

TEMPLATE = Path(__file__).with_name("template.md")
KEEP_LINES = ("|", "#", "- ", "    ")  # paragraphs starting so are kept line by line


def sections(text: str) -> dict[str, str]:
    """The template's ``@@ name`` sections (the comment before the first one is dropped)."""
    out: dict[str, str] = {}
    name = None
    for line in text.splitlines():
        if line.startswith("@@ "):
            name = line[3:].strip()
            out[name] = ""
        elif name is not None:
            out[name] += line + "\n"
    return out


def fill(section: str, values: dict[str, Any]) -> str:
    """One section with ``values`` substituted; each prose paragraph on one line."""
    paragraphs = section.strip("\n").split("\n\n")
    out = []
    for p in paragraphs:
        lines = p.split("\n")
        joined = p if lines[0].startswith(KEEP_LINES) else " ".join(line.strip() for line in lines)
        out.append(string.Template(joined).substitute(values))
    return "\n\n".join(out)


def render(results: list[dict[str, Any]], sweep: list[dict[str, Any]], args: argparse.Namespace,
           facts: dict[str, str], started: str, code: tuple[dict[str, Any], dict[str, Any]],
           run_views: list[dict[str, Any]] | None = None, view_size: tuple[int, int] | None = None) -> str:
    """The page; ``view_size``: (bytes of a view without neighbours, bytes per neighbour) of
    the run's protocol (runtime_bench.analysis.view_size; None: V2_VIEW_SIZE, what results
    written before they recorded it had)."""
    overhead, per_neighbour = view_size or V2_VIEW_SIZE
    floors = {r["n"]: r for r in results if r.get("echo")}  # the echo floor of each N
    results = [r for r in results if not r.get("echo")]
    ok = [r for r in results if not r["failed"]]
    cores = int(facts["cores"])
    parts = sections(TEMPLATE.read_text())
    values = {
        "started": started, "agents": " ".join(str(r["n"]) for r in results),
        "seconds": f"{args.seconds:g}", "seed": args.seed,
        "command": f"    {results[0]['command']}" if results else "",
        **{k: facts[k] for k in ("cpu", "cores", "memory", "kernel", "python", "zenoh", "numpy", "msgpack")},
        "code_line": code_line(*code), "scenario": args.scenario, "method": args.method,
        "ticks": round(args.seconds / PERIOD), "sample_interval": f"{args.sample_interval:g}",
        "overhead": overhead, "per_neighbour": per_neighbour, "all_cores": 100 * cores,
        "load_wait": f"{args.load_wait:g}", "max_load": f"{args.max_load:g}",
        "busy_wait": f"{args.busy_wait:g}", "max_busy": f"{args.max_busy:g}",
        "max_others": f"{args.max_others:g}", "reruns": args.reruns,
        "old_view_ms": f"{OLD_VIEW * 1e3:.0f}",
        "latency_table": latency_table(results), "cpu_table": cpu_table(ok, overhead, per_neighbour),
        "machine_table": machine_table(ok), "startup_table": startup_table(results),
        "verdicts": "\n".join(verdicts(results, floors, sweep)),
    }
    text = [fill(parts["head"], values)]
    paired = [(r, floors[r["n"]]) for r in ok if r["n"] in floors and not floors[r["n"]]["failed"]]
    if paired:
        text.append(fill(parts["echo"], {**values, "echo_table": echo_table(paired),
                                         "thread_table": thread_table(paired)}))
    burst = [r for r in ok if r["cpu_ms_per_tick"] is not None]
    if burst:
        text.append(fill(parts["burst"], {**values, "estimates": estimates(burst, cores)}))
    if sweep:
        text.append(fill(parts["sweep"], {**values, "sweep_table": sweep_table(sweep)}))
    if run_views:
        text.append(fill(parts["run_views"], {**values, "run_views_table": run_views_table(run_views, overhead, per_neighbour)}))
    failed = [r for r in results if r["failed"]]
    if failed:
        text.append(fill(parts["failed"], {"failures": failures(failed)}))
    notes = cleanup_notes(results)
    if notes:
        text.append(fill(parts["cleanup"], {"notes": "\n".join(notes)}))
    return "\n\n".join(text).rstrip() + "\n"


def latency_table(results: list[dict[str, Any]]) -> str:
    L = ["| agents | ticks | stepping wall time [s] (real-time factor) | p50 [ms] | p99 [ms] | max [ms] | deadline misses | per agent-tick | late actions (per agent-tick) | world overruns | decision p50 / p99 [us] | arrived | collisions |",
         "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in results:
        if r["failed"]:
            L.append(f"| {r['n']} | failed: see below | | | | | | | | | | | |")
            continue
        d = r["decision_us"] or {}
        late_share = r["late_actions"] / (r["n"] * r["ticks"]) if r["ticks"] else None
        L.append(f"| {r['n']} | {r['ticks']} | {r['wall_time']:.1f} ({r['ticks'] * PERIOD / r['wall_time']:.2f}) | "
                 f"{fmt(r['p50'], '.2f')} | {fmt(r['p99'], '.2f')} | "
                 f"{fmt(r['max'], '.2f')} | {r['deadline_misses']} | {fmt(r['miss_rate'], '.2%')} | "
                 f"{r['late_actions']} ({fmt(late_share, '.2%')}) | {r['world_overruns']} | {fmt(d.get('p50'), '.0f')} / "
                 f"{fmt(d.get('p99'), '.0f')} | {r['arrived']}/{r['n']} | {r['collisions']} |")
    return "\n".join(L)


def _ratio(a: float | None, b: float | None) -> str:
    return "-" if a is None or b is None or not b > 0 else f"{a / b:.2f}"


def echo_table(paired: list[tuple[dict[str, Any], dict[str, Any]]]) -> str:
    """Each figure of the real run beside the echo floor's of the same N, and their ratio."""
    L = ["| agents | CPU/agent/tick: real / echo [ms] (ratio) | p50: real / echo [ms] | p99: real / echo [ms] (ratio) | deadline misses: real / echo | late actions: real / echo | real-time factor: real / echo | world overruns: real / echo | view bytes/agent/s: real / echo |",
         "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r, e in paired:
        L.append(f"| {r['n']} | {fmt(r['cpu_ms_per_tick'], '.3f')} / {fmt(e['cpu_ms_per_tick'], '.3f')} "
                 f"({_ratio(r['cpu_ms_per_tick'], e['cpu_ms_per_tick'])}) | {fmt(r['p50'], '.2f')} / "
                 f"{fmt(e['p50'], '.2f')} | {fmt(r['p99'], '.2f')} / {fmt(e['p99'], '.2f')} "
                 f"({_ratio(r['p99'], e['p99'])}) | {r['deadline_misses']} / {e['deadline_misses']} | "
                 f"{r['late_actions']} / {e['late_actions']} | {r['ticks'] * PERIOD / r['wall_time']:.2f} / "
                 f"{e['ticks'] * PERIOD / e['wall_time']:.2f} | {r['world_overruns']} / {e['world_overruns']} | "
                 f"{fmt(r['view_bytes'], ',.0f')} / {fmt(e['view_bytes'], ',.0f')} |")
    return "\n".join(L)


def thread_table(paired: list[tuple[dict[str, Any], dict[str, Any]]]) -> str:
    """An agent process's CPU per tick by thread, real and echo."""
    kinds: list[str] = []
    for r, e in paired:
        for split in (r.get("threads_ms_per_tick"), e.get("threads_ms_per_tick")):
            for kind in split or {}:
                if kind not in kinds:
                    kinds.append(kind)
    L = ["| agents | agents run | " + " | ".join(f"{k} [ms]" for k in kinds) + " | all threads [ms] |",
         "| ---: | --- |" + " ---: |" * (len(kinds) + 1)]
    for r, e in paired:
        for label, x in (("real", r), ("echo", e)):
            split = x.get("threads_ms_per_tick") or {}
            L.append(f"| {r['n']} | {label} | " + " | ".join(fmt(split.get(k), '.3f') for k in kinds)
                     + f" | {fmt(sum(split.values()) if split else None, '.3f')} |")
    return "\n".join(L)


def cpu_table(ok: list[dict[str, Any]], overhead: int, per_neighbour: int) -> str:
    L = ["| agents | CPU/agent mean (max) [% core] | CPU/agent/tick [ms] | idle agent CPU [% core] | RSS/agent median (max) [MB] | PSS/agent [MB] | view bytes/agent/s | neighbours/view | TCP received bytes/agent/s | TCP sent bytes/agent/s |",
         "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in ok:
        nbrs = None if r["view_bytes"] is None else (r["view_bytes"] * PERIOD - overhead) / per_neighbour
        L.append(f"| {r['n']} | {fmt(r['cpu_mean'], '.2f')} ({fmt(r['cpu_max'], '.2f')}) | "
                 f"{fmt(r['cpu_ms_per_tick'], '.2f')} | {fmt(r['idle_cpu_pct'], '.2f')} ({r['idle_count']}) | "
                 f"{fmt(r['rss_median_mb'])} ({fmt(r['rss_max_mb'])}) | {fmt(r['pss_median_mb'])} | "
                 f"{fmt(r['view_bytes'], ',.0f')} | {fmt(nbrs, '.1f')} | {fmt(r['tcp_rx'], ',.0f')} | "
                 f"{fmt(r['tcp_tx'], ',.0f')} |")
    return "\n".join(L)


def machine_table(ok: list[dict[str, Any]]) -> str:
    L = ["| agents | agents, all [%] | world [%] | router [%] | launcher [%] | sampler [%] | all parts [%] | machine busy [%] | irq+softirq [%] | steal [%] | others [%] | world RSS [MB] | router RSS [MB] |",
         "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in ok:
        all_agents = None if r["cpu_mean"] is None else r["cpu_mean"] * r["agents_sampled"]
        L.append(f"| {r['n']} | {fmt(all_agents)} | {fmt(r['world_cpu'])} | {fmt(r['router_cpu'])} | "
                 f"{fmt(r['launch_cpu'])} | {fmt(r['bench_cpu'])} | {fmt(r['ours_cpu'])} | "
                 f"{fmt(r['machine_cpu'])} | {fmt(r['irq_cpu'])} | {fmt(r['steal_cpu'])} | {fmt(r['others_cpu'])} | {fmt(r['world_rss_mb'])} | "
                 f"{fmt(r['router_rss_mb'])} |")
    return "\n".join(L)


def startup_table(results: list[dict[str, Any]]) -> str:
    L = ["| agents | join [s] | agent start-up median (max) [s] | start-up CPU/agent [s] | load at start | busy before [% core] | waited [s] | attempt |",
         "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in results:
        if r["failed"]:
            L.append(f"| {r['n']} | failed | | | {r['load1']:.2f} | {r['busy_before_pct']:.0f} | {r['waited_s']:.0f} | {r['attempt']} |")
            continue
        L.append(f"| {r['n']} | {r['join_s']:.1f} | {fmt(r['startup_median_s'], '.2f')} "
                 f"({fmt(r['startup_max_s'], '.2f')}) | {fmt(r['boot_cpu_median_s'], '.2f')} | "
                 f"{r['load1']:.2f} | {r['busy_before_pct']:.0f} | {r['waited_s']:.0f} | {r['attempt']}"
                 f"{attempts(r)} |")
    return "\n".join(L)


def estimates(burst: list[dict[str, Any]], cores: int) -> str:
    return "\n".join(
        f"- N = {r['n']}: {r['n']} x {r['cpu_ms_per_tick']:.2f} ms of agent CPU per tick / "
        f"{cores} cores = {r['n'] * r['cpu_ms_per_tick'] / cores:.1f} ms; measured p50 "
        f"{fmt(r['p50'], '.1f')} ms, p99 {fmt(r['p99'], '.1f')} ms; all parts used "
        f"{fmt(r['ours_cpu'], '.0f')} % of {100 * cores} %." for r in burst)


def sweep_table(sweep: list[dict[str, Any]]) -> str:
    L = [f"| agents | arena side [m] | neighbours/view (mean), widest reach | view bytes/agent/s | neighbours/view, reach 2 ticks | view bytes/agent/s | world: packing one tick's views [ms] | agent: answer() per fresh view [us] | per view {OLD_VIEW * 1e3:.0f} ms old [us] | of which decoding the view [us] |",
         "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for s in sweep:
        quick = (f"{s['quick_neighbours']:.1f} | {s['quick_bytes_per_s']:,.0f}" if "quick_neighbours" in s
                 else "- | -")
        L.append(f"| {s['n']} | {s['side']:.1f} | {s['neighbours']:.1f} | {s['bytes_per_s']:,.0f} | {quick} | "
                 f"{s['pack_ms']:.2f} | {s['answer_us']:.0f} | {s['answer_old_us']:.0f} | {s['unpack_us']:.0f} |")
    return "\n".join(L)


def run_views_table(rows: list[dict[str, Any]], overhead: int, per_neighbour: int) -> str:
    L = ["| agents | ticks | on the move | arrived at the end | K nearest within range / view | told, reach 2 ticks | view bytes/agent/s | told, widest reach (10 ticks) | view bytes/agent/s |",
         "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        L.append(f"| {r['n']} | {r['ticks']} | {r['moving']:.0%} | {r['arrived']}/{r['n']} | {r['k_nearest']:.2f} | "
                 f"{r['short']:.2f} | {(overhead + per_neighbour * r['short']) / PERIOD:,.0f} | {r['widest']:.2f} | "
                 f"{(overhead + per_neighbour * r['widest']) / PERIOD:,.0f} |")
    return "\n".join(L)


def failures(failed: list[dict[str, Any]]) -> str:
    L: list[str] = []
    for r in failed:
        L += [f"N = {r['n']}: launch exited with status {r['launch_status']}"
              f"{' after the time allowed' if r['timed_out'] else ''}, {r.get('since_launch_s')} s after "
              f"it started; {r.get('agents_found')} agent processes found, "
              f"{r.get('agents_alive', '?')} seen alive. The end of its stderr and of the world's log:",
              "", "```", (r["launch_stderr"].strip()[-1200:] or "(empty)"), "---",
              (r.get("world_log_tail", "").strip()[-1200:] or "(empty)"), "```", ""]
    return "\n".join(L)


def cleanup_notes(results: list[dict[str, Any]]) -> list[str]:
    return [f"N = {r['n']}: processes left after the launch stopped, killed by pid: "
            f"{r['killed_leftovers']}; still there: {r['leftovers_after']}."
            for r in results if r.get("killed_leftovers") or r.get("leftovers_after")]


def code_line(before: dict[str, Any], after: dict[str, Any]) -> str:
    line = f"Code: commit {before['commit']}"
    if before["dirty"]:
        line += f" with uncommitted changes to {', '.join(f'`{p}`' for p in before['dirty'])}"
    line += f" (swarm/ and rlorca/ fingerprint {before['fingerprint']})"
    if after["fingerprint"] == before["fingerprint"]:
        if after["commit"] != before["commit"]:
            line += (f"; commits made while the benchmark ran (to {after['commit']}) left swarm/ and "
                     "rlorca/ as they were (same fingerprint at the end)")
    else:
        changed = set(before["dirty"]) | set(after["dirty"])
        if after["commit"] != before["commit"]:
            changed |= set(subprocess.run(
                ["git", "diff", "--name-only", before["commit"], after["commit"], "--", "swarm", "rlorca"],
                cwd=ROOT, capture_output=True, text=True, check=False).stdout.split())
        line += (f"; **the code changed while the benchmark ran** (commit {after['commit']}, "
                 f"fingerprint {after['fingerprint']} at the end; files that differ: "
                 f"{', '.join(f'`{p}`' for p in sorted(changed)) or 'none listed'}), so later runs "
                 "may have measured different code")
    return line + "."

