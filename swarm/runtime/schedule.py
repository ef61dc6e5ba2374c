"""A fault schedule: what goes wrong when, in simulated time (``--faults FILE.toml``).

    # faults.toml: each [[fault]] happens once, at simulated time `at` [s]
    [[fault]]
    at = 2.0
    kill = [3, 4]          # SIGKILL these agents' processes (swarm launch does it)

    [[fault]]
    at = 3.0
    pause = [5]            # SIGSTOP agent 5's process, SIGCONT it `for` seconds later
    for = 1.5

    [[fault]]
    at = 4.0
    kill_world = true      # SIGKILL the world (with --restart, launch resumes it)

    [[fault]]
    at = 5.0               # from now on, every message between world and agents:
    latency = 80           # [ms] one-way delay
    jitter = 10            # [ms] +/- spread
    drop = 0.2             # probability of loss

    [[fault]]
    at = 6.0
    cut = [0, 1, 2]        # these agents hear nothing and are not heard for `for` seconds
    for = 2.0

Process faults (``kill``, ``pause``, ``kill_world``) are carried out by ``swarm launch``,
which owns the processes; network faults (``latency``/``jitter``/``drop``, ``cut``) by the
world, on the views it sends and the actions it receives. The world logs every entry as a
``fault`` event when its time comes. :func:`load_schedule` rejects unknown keys, bad
types and agent ids outside the run, naming the entry.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from swarm.errors import UsageError

PROCESS_KINDS = ("kill", "pause", "kill_world")
NETWORK_KINDS = ("link", "cut")


@dataclass(frozen=True)
class Fault:
    at: float  #: [s] simulated time
    kind: str  #: "kill", "pause", "kill_world", "link" or "cut"
    agents: tuple[int, ...] = ()
    duration: float = 0.0  #: [s] pause and cut
    latency: float | None = None  #: [s] link
    jitter: float | None = None  #: [s] link
    drop: float | None = None  #: link

    def describe(self) -> str:
        if self.kind == "kill":
            return "killed (SIGKILL)"
        if self.kind == "pause":
            return f"paused (SIGSTOP) for {self.duration:g} s"
        if self.kind == "kill_world":
            return "the world killed (SIGKILL)"
        if self.kind == "cut":
            return f"cut off the network for {self.duration:g} s"
        parts = []
        if self.latency is not None:
            parts.append(f"latency {self.latency * 1e3:g} ms")
        if self.jitter is not None:
            parts.append(f"jitter {self.jitter * 1e3:g} ms")
        if self.drop is not None:
            parts.append(f"drop {self.drop:.0%}")
        return "link now " + ", ".join(parts)


@dataclass
class Schedule:
    faults: list[Fault] = field(default_factory=list)
    _next: int = 0

    def due(self, time: float) -> list[Fault]:
        """The faults whose time has come by simulated ``time`` [s], each returned once."""
        out = []
        while self._next < len(self.faults) and self.faults[self._next].at <= time + 1e-9:
            out.append(self.faults[self._next])
            self._next += 1
        return out


_KEYS = {"at", "kill", "pause", "for", "kill_world", "latency", "jitter", "drop", "cut"}


def load_schedule(path: Path, agents: int) -> Schedule:
    """The schedule in the TOML file ``path`` for a run of ``agents``; UsageError otherwise."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise UsageError(f"--faults {path}: cannot read it ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"--faults {path} is not valid TOML ({exc})") from None
    unknown = sorted(set(data) - {"fault"})
    if unknown:
        raise UsageError(f"--faults {path}: unknown table(s) {unknown}; write [[fault]] entries")
    faults = []
    for n, entry in enumerate(data.get("fault", []), start=1):
        faults.extend(_entry(entry, n, path, agents))
    faults.sort(key=lambda f: f.at)
    return Schedule(faults)


def _entry(entry: dict, n: int, path: Path, agents: int) -> list[Fault]:
    where = f"--faults {path}, fault {n}"
    unknown = sorted(set(entry) - _KEYS)
    if unknown:
        raise UsageError(f"{where}: unknown key(s) {unknown}; valid keys are {sorted(_KEYS)}")
    at = entry.get("at")
    if isinstance(at, bool) or not isinstance(at, (int, float)) or not (at >= 0 and math.isfinite(at)):
        raise UsageError(f"{where}: `at` must be a simulated time in seconds, 0 or more")

    def ids(key: str) -> tuple[int, ...]:
        value = entry[key]
        if not isinstance(value, list) or not value or not all(
                isinstance(i, int) and not isinstance(i, bool) and 0 <= i < agents for i in value):
            raise UsageError(f"{where}: `{key}` must be a list of agent ids 0 to {agents - 1}")
        return tuple(value)

    def duration() -> float:
        value = entry.get("for")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise UsageError(f"{where}: `for` must be a positive number of seconds")
        return float(value)

    out = []
    if "kill" in entry:
        out.append(Fault(float(at), "kill", ids("kill")))
    if "pause" in entry:
        out.append(Fault(float(at), "pause", ids("pause"), duration()))
    if "cut" in entry:
        out.append(Fault(float(at), "cut", ids("cut"), duration()))
    if entry.get("kill_world") is True:
        out.append(Fault(float(at), "kill_world"))
    link = {k: entry[k] for k in ("latency", "jitter", "drop") if k in entry}
    if link:
        for k, v in link.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0 or (k == "drop" and v > 1):
                raise UsageError(f"{where}: `{k}` must be {'a probability 0 to 1' if k == 'drop' else '0 or more ms'}")
        out.append(Fault(float(at), "link", latency=None if "latency" not in link else link["latency"] / 1e3,
                         jitter=None if "jitter" not in link else link["jitter"] / 1e3,
                         drop=None if "drop" not in link else float(link["drop"])))
    if not out:
        raise UsageError(f"{where}: says nothing happens; give kill, pause, kill_world, cut or latency/jitter/drop")
    if "for" in entry and not any(f.kind in ("pause", "cut") for f in out):
        raise UsageError(f"{where}: `for` goes with pause or cut")
    return out
