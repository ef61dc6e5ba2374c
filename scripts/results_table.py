"""docs/results.md from run summaries: pure functions, no I/O (``scripts/eval_table.py``
runs the scenarios and hands the summaries here).

Every number printed is a field of some run's summary.json, formatted by :func:`number`
with the digits of :data:`DIGITS`, or an aggregate over the seeds of one scenario computed
by :func:`aggregate` (each aggregate's rule is printed under its table). A run in which not
everyone arrived, or that had a contact, says so in words in its "outcome" cell.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

DIGITS = {"min_clearance": 4, "mean_extra_time": 2, "max_extra_time": 2,
          "path_length_ratio": 3, "steer_rate": 3, "jerk": 2, "sim_time": 2}
"""Decimals printed per summary field."""
NONE = "–"  # a metric that has no value (nobody arrived: no extra time)
NOT_APPLICABLE = "n/a (holonomic)"  # smoothness of the RVO2 runs
METHOD_NOTES = {
    "rl-orca": "policy + ORCA-constrained QP (the paper)",
    "rl": "policy only, no constraints (ablation)",
    "orca": "ORCA velocity + tracking controller",
    "rvo2": "RVO2 library, holonomic discs",
    "rvo2-perturbed": "rvo2 with preferred velocities perturbed below 1e-4 m/s (RVO2's Blocks example)",
}
COLUMNS = ("method", "outcome", "arrived", "contacts", "min clearance [m]",
           "extra time mean / worst [s]", "path length ratio", "steer rate [rad/s]",
           "jerk [m/s³]", "stop")


@dataclass(frozen=True)
class Case:
    """One scenario of the table (several runs when it has several seeds)."""

    key: str  #: what ``--scenarios`` calls it, e.g. "swap3"
    label: str  #: short name in sentences, e.g. "swap 3"
    title: str  #: heading, e.g. "swap, 3 agents"
    scenario: str  #: rlorca scenario name
    agents: int
    spacing: float | None = None  #: [diameters]; None for the scenario's default
    seeds: tuple[int, ...] = (0,)
    note: str = ""  #: where it comes from (paper figure, contract)


@dataclass
class Report:
    """Everything the page shows besides the runs."""

    command: str
    generated: str  #: date and time, UTC
    machine: str
    wall_time: float  #: [s] the whole table
    jobs: int
    policy_lines: list[str]
    params: Mapping[str, Any]  #: DecisionParams as a plain dict
    max_time: float | None = None  #: [s] the override, if any
    extra_lines: list[str] = field(default_factory=list)
    robots: str = "bicycles"  #: what the fleet is, in a sentence: "bicycles", "a mixed fleet", ...
    title: str = "Results"  #: the page's heading


# -- numbers -------------------------------------------------------------------------------
def number(value: float | None, key: str) -> str:
    """``value`` with the digits of ``key``; :data:`NONE` for null."""
    return NONE if value is None else f"{value:.{DIGITS[key]}f}"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def outcome(summary: Mapping[str, Any]) -> str:
    """In words: who arrived and whether anyone touched; failures in bold."""
    n, arrived, contacts = summary["agents"], summary["arrived"], summary["collisions"]
    if arrived == n:
        reach = f"all {n} arrived"
    else:
        stuck = summary.get("stuck") or 0
        reach = f"**{summary['stop_reason']}: {arrived}/{n} arrived"
        reach += f", {stuck} stuck**" if stuck else "**"
    touch = "no contact" if contacts == 0 else f"**{_plural(contacts, 'contact')}**"
    walls = summary.get("obstacle_collisions")
    if walls is not None:  # a run with static obstacles
        touch += ", no obstacle contact" if walls == 0 else f", **{_plural(walls, 'obstacle contact')}**"
    return f"{reach}, {touch}"


def _smoothness(summary: Mapping[str, Any], key: str) -> str:
    if summary.get(key) is None and summary.get("smoothness"):
        return NOT_APPLICABLE
    return number(summary.get(key), key)


def run_cells(summary: Mapping[str, Any]) -> list[str]:
    """One table row for one run (the columns of :data:`COLUMNS`)."""
    return [
        summary["method"], outcome(summary), f"{summary['arrived']}/{summary['agents']}",
        str(summary["collisions"]), number(summary["min_clearance"], "min_clearance"),
        f"{number(summary['mean_extra_time'], 'mean_extra_time')} / "
        f"{number(summary['max_extra_time'], 'max_extra_time')}",
        number(summary["path_length_ratio"], "path_length_ratio"),
        _smoothness(summary, "steer_rate"), _smoothness(summary, "jerk"),
        f"{summary['stop_reason']} at {number(summary['sim_time'], 'sim_time')} s",
    ]


def _weighted_mean(values: Sequence[float | None], weights: Sequence[int]) -> float | None:
    pairs = [(v, w) for v, w in zip(values, weights) if v is not None and w > 0]
    total = sum(w for _, w in pairs)
    return sum(v * w for v, w in pairs) / total if total else None


def _mean(values: Sequence[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return sum(kept) / len(kept) if kept else None


AGGREGATE_RULES = (
    "arrived, contacts: sums over the seeds (the percentage is the mean arrival rate); min clearance: the smallest; mean extra time "
    "and path length ratio: over every agent that arrived, in any seed (the per-seed means "
    "weighted by arrivals); worst extra time: the largest; steer rate, jerk: mean of the "
    "per-seed values; stop: how many seeds ended each way."
)


def aggregate(summaries: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One seed-free summary of ``summaries`` (same scenario and method), by
    :data:`AGGREGATE_RULES`."""
    arrived = [s["arrived"] for s in summaries]
    clearances = [s["min_clearance"] for s in summaries if s["min_clearance"] is not None]
    worst = [s["max_extra_time"] for s in summaries if s["max_extra_time"] is not None]
    return {
        "method": summaries[0]["method"],
        "seeds": [s["seed"] for s in summaries],
        "agents": sum(s["agents"] for s in summaries),
        "arrived": sum(arrived),
        "collisions": sum(s["collisions"] for s in summaries),
        "min_clearance": min(clearances) if clearances else None,
        "mean_extra_time": _weighted_mean([s["mean_extra_time"] for s in summaries], arrived),
        "max_extra_time": max(worst) if worst else None,
        "path_length_ratio": _weighted_mean([s["path_length_ratio"] for s in summaries], arrived),
        "steer_rate": _mean([s["steer_rate"] for s in summaries]),
        "jerk": _mean([s["jerk"] for s in summaries]),
        "smoothness": summaries[0].get("smoothness"),
        "stops": Counter(s["stop_reason"] for s in summaries),
        "failed": [s for s in summaries if s["arrived"] < s["agents"] or s["collisions"]],
    }


def aggregate_outcome(agg: Mapping[str, Any]) -> str:
    seeds = len(agg["seeds"])
    failed = agg["failed"]
    if not failed:
        return f"all arrived, no contact, in {seeds}/{seeds} seeds"
    details = []
    for s in failed:
        bits = []
        if s["arrived"] < s["agents"]:
            bits.append(f"{s['stop_reason']} {s['arrived']}/{s['agents']}")
        if s["collisions"]:
            bits.append(_plural(s["collisions"], "contact"))
        details.append(f"s{s['seed']}: {', '.join(bits)}")
    return f"**{len(failed)}/{seeds} seeds failed** ({'; '.join(details)})"


def aggregate_cells(agg: Mapping[str, Any]) -> list[str]:
    stops = ", ".join(f"{reason} ×{count}" for reason, count in sorted(agg["stops"].items()))
    return [
        agg["method"], aggregate_outcome(agg),
        f"{agg['arrived']}/{agg['agents']} ({agg['arrived'] / agg['agents']:.1%})",
        str(agg["collisions"]), number(agg["min_clearance"], "min_clearance"),
        f"{number(agg['mean_extra_time'], 'mean_extra_time')} / "
        f"{number(agg['max_extra_time'], 'max_extra_time')}",
        number(agg["path_length_ratio"], "path_length_ratio"),
        _smoothness(agg, "steer_rate"), _smoothness(agg, "jerk"), stops,
    ]


# -- markdown ------------------------------------------------------------------------------
def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(header), line(["---"] * len(header)), *map(line, rows)])


def _case_setup(case: Case, summaries: Sequence[Mapping[str, Any]]) -> str:
    first = summaries[0]
    seeds = sorted({s["seed"] for s in summaries})
    seed_text = (f"seed {seeds[0]}" if len(seeds) == 1
                 else f"seeds {seeds[0]}–{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1))
                 else "seeds " + ", ".join(map(str, seeds)))
    note = f"{case.note}. " if case.note else ""
    return (f"{note}`--scenario {case.scenario} --agents {case.agents}` at "
            f"{first['spacing']:g} diameters of start spacing, {seed_text}, time limit "
            f"{first['max_time']:g} s.")


def case_section(case: Case, runs: Mapping[str, Sequence[Mapping[str, Any]]]) -> str:
    """The section of one scenario; ``runs`` maps method to its summaries (one per seed)."""
    out = [f"### {case.title}", ""]
    any_runs = [s for summaries in runs.values() for s in summaries]
    out += [_case_setup(case, any_runs), ""]
    if len(case.seeds) == 1:
        out.append(markdown_table(COLUMNS, [run_cells(s[0]) for s in runs.values()]))
        return "\n".join(out) + "\n"
    out.append(markdown_table(COLUMNS, [aggregate_cells(aggregate(s)) for s in runs.values()]))
    out += ["", f"Over the seeds: {AGGREGATE_RULES}", "",
            "<details><summary>Per seed</summary>", ""]
    rows = []
    for seed in case.seeds:
        for summaries in runs.values():
            for s in summaries:
                if s["seed"] == seed:
                    rows.append([str(seed), *run_cells(s)])
    out += [markdown_table(("seed", *COLUMNS), rows), "", "</details>"]
    return "\n".join(out) + "\n"


# -- across scenarios ----------------------------------------------------------------------
def _label(case: Case, summary: Mapping[str, Any]) -> str:
    return case.label if len(case.seeds) == 1 else f"{case.label} s{summary['seed']}"


def method_totals(cases: Sequence[Case], results: Mapping[str, Mapping[str, Sequence[Mapping]]],
                  method: str) -> dict[str, Any]:
    """Totals of one method over every run of every case."""
    runs = [(case, s) for case in cases for s in results.get(case.key, {}).get(method, [])]
    clearances = [s["min_clearance"] for _, s in runs if s["min_clearance"] is not None]
    return {
        "runs": len(runs),
        "all_arrived": sum(s["arrived"] == s["agents"] for _, s in runs),
        "with_contacts": [(c, s) for c, s in runs if s["collisions"]],
        "contacts": sum(s["collisions"] for _, s in runs),
        "short": [(c, s) for c, s in runs if s["arrived"] < s["agents"]],
        "stops": Counter(s["stop_reason"] for _, s in runs),
        "min_clearance": min(clearances) if clearances else None,
    }


def method_note(method: str, robots: str) -> str:
    """What ``method`` is, for a fleet of ``robots`` (a plural noun, e.g. "unicycles")."""
    note = METHOD_NOTES.get(method, "")
    return f"{note}, {robots}" if method in ("rl-orca", "rl", "orca") else note


def overview(cases, results, methods, robots: str = "bicycles") -> str:
    header = ("method", "what it is", "runs", "everyone arrived", "runs with contacts",
              "contacts", "deadlocks", "stopped at the time limit", "smallest clearance [m]")
    rows = []
    for m in methods:
        t = method_totals(cases, results, m)
        rows.append([m, method_note(m, robots), str(t["runs"]),
                     f"{t['all_arrived']}/{t['runs']}", str(len(t["with_contacts"])),
                     str(t["contacts"]), str(t["stops"].get("deadlock", 0)),
                     str(t["stops"].get("max_time", 0)),
                     number(t["min_clearance"], "min_clearance")])
    return markdown_table(header, rows)


def _names(items: Sequence[str]) -> str:
    items = list(items)
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def findings(cases, results, methods, robots: str = "bicycles") -> list[str]:
    """The "what this shows" sentences, each read off the numbers."""
    totals = {m: method_totals(cases, results, m) for m in methods}
    out = []
    clean = [m for m in methods if totals[m]["runs"] and not totals[m]["contacts"]]
    if clean:
        out.append(f"No contact in any run: {_names(clean)}.")
    for m in methods:
        t = totals[m]
        if t["contacts"]:
            where = [f"{_label(c, s)} ({s['collisions']})" for c, s in t["with_contacts"]]
            deepest = -t["min_clearance"] * 1000.0  # [mm]
            out.append(f"{m} had {_plural(t['contacts'], 'contact')} in "
                       f"{len(t['with_contacts'])} of {t['runs']} runs, the deepest overlapping "
                       f"by {deepest:.3g} mm: {', '.join(where)}.")
    home = [m for m in methods if _everyone_home(totals[m])]
    if home:
        out.append(f"Everyone arrived in every run: {_names(home)}.")
    for m in methods:
        t = totals[m]
        if t["short"]:
            where = [f"{_label(c, s)} ({s['stop_reason']}, {s['arrived']}/{s['agents']})"
                     for c, s in t["short"]]
            out.append(f"{m}: not everyone arrived in {len(t['short'])} of {t['runs']} runs: "
                       f"{', '.join(where)}.")
    if "rl-orca" in methods and "rl" in methods:
        a, b = totals["rl-orca"], totals["rl"]
        out.append(
            f"The same policy with and without the ORCA-constrained QP: rl-orca "
            f"{_plural(a['contacts'], 'contact')}, smallest clearance "
            f"{number(a['min_clearance'], 'min_clearance')} m; rl "
            f"{_plural(b['contacts'], 'contact')}, smallest clearance "
            f"{number(b['min_clearance'], 'min_clearance')} m.")
    if "rl-orca" in methods and "orca" in methods:
        out.append(_time_comparison(cases, results, "rl-orca", "orca"))
    rvo2 = [m for m in methods if m.startswith("rvo2")]
    if rvo2:
        out.append(f"{_names(rvo2)}: holonomic discs that change velocity instantly, so the "
                   f"times and path lengths are not a like-for-like comparison with the "
                   f"{robots}; they show what ORCA itself does on the same geometry.")
    return [line for line in out if line]


def _everyone_home(t: Mapping[str, Any]) -> bool:
    return bool(t["runs"]) and t["all_arrived"] == t["runs"]


def _time_comparison(cases, results, a: str, b: str) -> str:
    """How often ``a``'s mean extra time beat ``b``'s where both brought everyone home
    without contact."""
    both, a_better, pairs = 0, 0, []
    for case in cases:
        for sa in results.get(case.key, {}).get(a, []):
            sb = [s for s in results[case.key].get(b, []) if s["seed"] == sa["seed"]]
            if not sb:
                continue
            sb = sb[0]
            ok = all(s["arrived"] == s["agents"] and not s["collisions"] for s in (sa, sb))
            if ok:
                both += 1
                a_better += sa["mean_extra_time"] < sb["mean_extra_time"]
                pairs.append((sa["mean_extra_time"], sb["mean_extra_time"]))
    if not both:
        return f"{a} and {b} never both brought everyone home without contact in the same run."
    mean_a = sum(p[0] for p in pairs) / both
    mean_b = sum(p[1] for p in pairs) / both
    return (f"In the {_plural(both, 'run')} where both {a} and {b} brought everyone home "
            f"without contact, {a}'s mean extra time was the lower in {a_better}; averaged "
            f"over those runs, {number(mean_a, 'mean_extra_time')} s for {a} against "
            f"{number(mean_b, 'mean_extra_time')} s for {b}.")


def render(report: Report, cases: Sequence[Case], methods: Sequence[str],
           results: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]]) -> str:
    """The whole page. ``results[case key][method]`` lists that method's summaries, one per
    seed in the case's seed order."""
    cases = [c for c in cases if c.key in results]
    out = [f"# {report.title}", "",
           "Generated by `scripts/eval_table.py`; every number below is read from a run's "
           "summary.json (or aggregated over seeds as stated). Do not edit it by hand: rerun "
           "the command.", "",
           f"- command: `{report.command}`",
           *[f"- {line}" for line in report.policy_lines],
           f"- generated: {report.generated} on {report.machine}",
           f"- wall time: {report.wall_time:.0f} s for {sum(len(s) for r in results.values() for s in r.values())} "
           f"runs with {report.jobs} worker process{'es' if report.jobs != 1 else ''}",
           "- decision parameters (rl-orca, rl, orca; rvo2 takes time_horizon, "
           "sensing_range as its neighbour distance and max_neighbours, with the bare disc "
           "radius: no safety_margin): "
           + ", ".join(f"{k} {v}" for k, v in report.params.items()),
           ]
    if report.max_time is not None:
        out.append(f"- **every run was cut at {report.max_time:g} s** (`--max-time`), not the "
                   "scenario's own time limit")
    out += [f"- {line}" for line in report.extra_lines]
    out += ["", "Columns: *contacts* counts a pair once per overlap of their discs; *min "
            "clearance* is the smallest centre distance minus both radii over the run "
            "(negative: overlap); *extra time* is arrival time minus the straight-line time "
            "at top speed, over the agents that arrived; *path length ratio* is distance "
            "driven over straight-line distance; *steer rate* and *jerk* are the mean "
            "absolute change of steering and acceleration per second before arrival "
            "(docs/run-directory.md). A run stops when everyone arrived, when every agent "
            "still driving made no 0.25 m of progress for 10 s (deadlock), or at its time "
            "limit.", "", "## Overview", "", overview(cases, results, methods, report.robots), "",
            "## What this shows", ""]
    out += [f"- {line}" for line in findings(cases, results, methods, report.robots)]
    out += ["", "## Per scenario", ""]
    for case in cases:
        out.append(case_section(case, {m: results[case.key][m] for m in methods
                                       if m in results[case.key]}))
    return "\n".join(out).rstrip() + "\n"
