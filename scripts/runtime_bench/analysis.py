"""From the samples of one run to its figures (:func:`analyse`), and the verdicts on the
targets."""

from __future__ import annotations

import statistics
from typing import Any

def _window(samples: list, start: float, end: float) -> tuple[Any, Any] | None:
    """First sample at or after ``start`` and last at or before ``end``."""
    inside = [s for s in samples if start <= s[0] <= end]
    if len(inside) < 2:
        return None
    return inside[0], inside[-1]


def _rate(samples: list, start: float, end: float, col: int) -> float | None:
    w = _window(samples, start, end)
    if w is None:
        return None
    a, b = w
    return (b[col] - a[col]) / (b[0] - a[0]) if b[0] > a[0] else None


def _pct(values: list[float], q: float) -> float:
    s = sorted(values)
    k = (len(s) - 1) * q / 100.0
    lo, hi = int(k), min(int(k) + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def stepping_wall_time(summary: dict[str, Any]) -> float:
    """[s] the run's stepping from its summary: ``runtime.stepping_wall_time`` (the world's
    first tick to its loop's end), or for a summary written before that figure existed its
    ``wall_time`` (which adds the wait for the last decision records, up to 2 s)."""
    stepping = (summary.get("runtime") or {}).get("stepping_wall_time")
    return float(stepping) if stepping is not None else float(summary["wall_time"])


def analyse(n, summary, parts, launch_part, machine, bench_cpu, start, end, t_launch, live, tcp) -> dict[str, Any]:
    rt = summary["runtime"]
    agents = [p for p in parts.values() if p.role == "agent"]
    world = next((p for p in parts.values() if p.role == "world"), None)
    router = next((p for p in parts.values() if p.role == "router"), None)
    # a margin of one sample at each end keeps start-up and shutdown out of the window
    cpu = [r for r in (_rate(p.samples, start, end, 1) for p in agents) if r is not None]
    rx, tx = [], []  # TCP payload bytes per second of each agent's connection to the router
    if len(tcp) == 2 and tcp[1][0] > tcp[0][0]:
        (ta, a), (tb, b) = tcp
        for p in agents:
            if p.pid in a and p.pid in b:
                rx.append((b[p.pid][0] - a[p.pid][0]) / (tb - ta))
                tx.append((b[p.pid][1] - a[p.pid][1]) / (tb - ta))
    rss_med = [statistics.median(s[2] for s in p.samples if start <= s[0] <= end) for p in agents
               if any(start <= s[0] <= end for s in p.samples)]
    rss_max = [max(s[2] for s in p.samples if start <= s[0] <= end) for p in agents
               if any(start <= s[0] <= end for s in p.samples)]
    pss = [p.pss_kb for p in agents if p.pss_kb is not None]

    def part_cpu(p):
        r = None if p is None else _rate(p.samples, start, end, 1)
        return None if r is None else round(100 * r, 1)

    def part_rss(p):
        if p is None:
            return None
        v = [s[2] for s in p.samples if start <= s[0] <= end]
        return round(max(v) / 1024, 1) if v else None

    mach = _rate(machine, start, end, 1)
    mach_tasks, mach_irq, mach_steal = (_rate(machine, start, end, c) for c in (2, 3, 4))
    bench = _rate(bench_cpu, start, end, 1)
    ours = sum(cpu) + sum(r for r in (_rate(p.samples, start, end, 1) for p in (world, router, launch_part)
                                      if p is not None) if r is not None) + (bench or 0.0)
    # start-up: exec of each agent process -> its liveliness token seen
    startup = []
    if live is not None:
        by_id = {p.agent: p for p in agents}
        for agent, seen in live.first_seen.items():
            if agent in by_id and agent not in live.at_subscription:
                startup.append(seen - by_id[agent].start)
    # idle agents: CPU rate between 0.5 s after the token was seen and stepping's start, for
    # agents alive at least 3 s before it (the session and the loop's wake-ups, no views)
    idle = []
    if live is not None:
        for p in agents:
            seen = live.first_seen.get(p.agent)
            if seen is not None and start - seen >= 3.0:
                r = _rate(p.samples, seen + 0.5, start, 1)
                if r is not None:
                    idle.append(r)
    # CPU seconds an agent had used when stepping started (its start-up cost): the first
    # sample after the start, less the stepping rate times the lag
    boot_cpu = []
    for p in agents:
        after = [s for s in p.samples if s[0] >= start]
        r = _rate(p.samples, start, end, 1)
        if after and r is not None:
            boot_cpu.append(max(after[0][1] - r * (after[0][0] - start), 0.0))
    ticks = int(summary["ticks"])
    lat = rt["tick_latency_ms"]
    return {
        "ticks": ticks, "wall_time": stepping_wall_time(summary), "stop_reason": summary.get("stop_reason"),
        "p50": lat["p50"], "p99": lat["p99"], "max": lat["max"],
        "decision_us": rt.get("decision_us"),
        "deadline_misses": summary["deadline_misses"],
        "miss_rate": summary["deadline_misses"] / (n * ticks) if ticks else None,
        "late_actions": rt["late_actions"], "world_overruns": rt["world_overruns"],
        "inbox_overflow": rt.get("inbox_overflow"), "agents_died": rt["agents_died"],
        "invalid_messages": summary["invalid_messages"],
        "arrived": summary["arrived"], "collisions": summary["collisions"],
        "view_bytes": rt["view_bytes_per_agent_per_s"],
        "tcp_rx": statistics.median(rx) if rx else None,
        "tcp_tx": statistics.median(tx) if tx else None,
        "tcp_window_s": round(tcp[1][0] - tcp[0][0], 1) if len(tcp) == 2 else None,
        "agents_sampled": len(cpu),
        "cpu_mean": 100 * statistics.fmean(cpu) if cpu else None,
        "cpu_max": 100 * max(cpu) if cpu else None,
        "rss_median_mb": statistics.median(rss_med) / 1024 if rss_med else None,
        "rss_max_mb": max(rss_max) / 1024 if rss_max else None,
        "pss_median_mb": statistics.median(pss) / 1024 if pss else None,
        "world_cpu": part_cpu(world), "world_rss_mb": part_rss(world),
        "router_cpu": part_cpu(router), "router_rss_mb": part_rss(router),
        "launch_cpu": part_cpu(launch_part),
        "bench_cpu": None if bench is None else round(100 * bench, 1),
        "machine_cpu": None if mach is None else round(100 * mach, 1),
        "ours_cpu": round(100 * ours, 1),
        "others_cpu": None if mach_tasks is None else round(100 * (mach_tasks - ours), 1),
        "irq_cpu": None if mach_irq is None else round(100 * mach_irq, 1),
        "steal_cpu": None if mach_steal is None else round(100 * mach_steal, 1),
        "idle_cpu_pct": 100 * statistics.median(idle) if idle else None,
        "idle_count": len(idle),
        "cpu_ms_per_tick": (statistics.fmean(cpu) * (end - start) / ticks * 1e3) if cpu and ticks else None,
        "join_s": round(start - t_launch, 2),
        "startup_median_s": statistics.median(startup) if startup else None,
        "startup_max_s": max(startup) if startup else None,
        "startup_count": len(startup),
        "boot_cpu_median_s": statistics.median(boot_cpu) if boot_cpu else None,
    }


# -- view sizes from geometry alone ---------------------------------------------------------


#: (bytes of a view without neighbours, bytes each neighbour adds) of the views a results.json
#: that does not record them was measured with: the protocol's version 2
V2_VIEW_SIZE = (150, 36)


def view_size() -> tuple[int, int]:
    """Bytes of a view with no neighbour, and what each neighbour adds (its id, its row of
    four floats, its arrived flag), as this checkout packs them."""
    import numpy as np

    from swarm.net.messages import pack_view

    def size(m: int) -> int:
        return len(pack_view(0, 0, np.zeros(4), np.zeros(2), np.zeros(2), False, bytes(4 * m), bytes(32 * m),
                             bytes(m), 0.0, 10))

    return size(0), size(1) - size(0)


# -- the document ---------------------------------------------------------------------------


def fmt(v: Any, spec: str = ".1f", none: str = "-") -> str:
    return none if v is None else format(v, spec)


def attempts(r: dict[str, Any]) -> str:
    tried = r.get("others_by_attempt") or []
    if len(tried) < 2:
        return ""
    return " of " + str(len(tried)) + " (others: " + ", ".join(
        "failed" if o is None else f"{o:.0f} %" for o in tried) + ")"


CPU_RATIO = 1.3  # an agent's CPU per tick over the echo agent's, at most
P99_RATIO = 1.3  # the 100-agent run's p99 over the echo floor's, at most
STALE_RATIO = 1.2  # answer() to a view 100 ms old over a fresh one's, at most
BYTES_RATIO = 1.2  # view bytes per agent, the largest N over the smallest, at most


def verdicts(results: list[dict[str, Any]], floors: dict[int, dict[str, Any]] | None = None,
             sweep: list[dict[str, Any]] | None = None) -> list[str]:
    """The targets of docs/runtime.md, met or not, from the real runs ``results``, the echo
    floor of each N (``floors``) and the geometry sweep."""
    floors, sweep = floors or {}, sweep or []
    by_n = {r["n"]: r for r in results}
    out = []
    r, e = by_n.get(100), floors.get(100)
    label = (f"- 100 agent processes in real time, no deadline miss, no late action, p99 at most "
             f"{P99_RATIO:g} x the echo floor's")
    if r is None or r["failed"] or e is None or e["failed"]:
        out.append(f"{label}: not measured{' (a run failed)' if r is not None or e is not None else ''}.")
    else:
        met = (r["deadline_misses"] == 0 and r["late_actions"] == 0 and r["p99"] is not None
               and e["p99"] and r["p99"] <= P99_RATIO * e["p99"] and r["ticks"] * 0.05 / r["wall_time"] >= 0.995)
        out.append(f"{label}: {'**met**' if met else '**not met**'}: p99 {fmt(r['p99'], '.2f')} ms against "
                   f"{fmt(e['p99'], '.2f')} ms (x{r['p99'] / e['p99']:.2f}), {r['deadline_misses']} deadline "
                   f"misses and {r['late_actions']} late actions in {r['ticks']} ticks (echo: "
                   f"{e['deadline_misses']} and {e['late_actions']}).")
    r = by_n.get(150)
    label = "- 150 agent processes at a real-time factor of 1.00"
    if r is None or r["failed"]:
        out.append(f"{label}: {'not measured' if r is None else '**not met**, the run failed'}.")
    else:
        factor = r["ticks"] * 0.05 / r["wall_time"]
        out.append(f"{label}: {'**met**' if factor >= 0.995 else '**not met**'}: {factor:.2f} "
                   f"({r['deadline_misses']} deadline misses, {r['world_overruns']} world overruns).")
    ratios = [(n, r["cpu_ms_per_tick"] / floors[n]["cpu_ms_per_tick"]) for n, r in by_n.items()
              if not r["failed"] and n in floors and not floors[n]["failed"]
              and r["cpu_ms_per_tick"] and floors[n]["cpu_ms_per_tick"]]
    label = f"- An agent's CPU per tick at most {CPU_RATIO:g} x the echo agent's"
    if ratios:
        met = all(x <= CPU_RATIO for _, x in ratios)
        out.append(f"{label}: {'**met**' if met else '**not met**'}: "
                   + ", ".join(f"x{x:.2f} at {n}" for n, x in ratios) + ".")
    elif results and floors:  # echo floors ran, but too short for the /proc samples to see CPU (10 ms ticks), or failed
        out.append(f"{label}: not measured (no real run with an echo floor beside it whose agents' CPU "
                   "the samples saw).")
    if sweep:
        worst = max(sweep, key=lambda s: s["answer_old_us"] / s["answer_us"])
        x = worst["answer_old_us"] / worst["answer_us"]
        out.append(f"- A view 100 ms old answered in at most {STALE_RATIO:g} x a fresh one's time: "
                   f"{'**met**' if x <= STALE_RATIO else '**not met**'}: at worst x{x:.2f} "
                   f"({worst['answer_old_us']:.0f} against {worst['answer_us']:.0f} us at N = {worst['n']}).")
    ok = [r for r in results if not r["failed"] and r["view_bytes"]]
    if len(ok) >= 2:
        lo, hi = ok[0], ok[-1]
        x = hi["view_bytes"] / lo["view_bytes"]
        out.append(f"- View bytes per agent flat in N (at most x{BYTES_RATIO:g} from N = {lo['n']} to "
                   f"{hi['n']}): {'**met**' if x <= BYTES_RATIO else '**not met**'}: "
                   f"{lo['view_bytes']:,.0f} to {hi['view_bytes']:,.0f} B/agent/s (x{x:.2f}); the "
                   "geometry table below gives the same from the start positions alone.")
    return out
