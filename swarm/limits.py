"""How many agents a command can run on this machine: the ceiling on ``--agents``.

Derived when the command starts from what the machine has now (available memory, the
process, thread and file limits) and what one agent costs, measured on this project's
machine (AMD EPYC, 2 cores, Python 3.11, zenoh 1.10.2; docs/runtime.md, "How many agents"):

* ``swarm launch``: one OS process per agent, each 23 MB of proportional set size (PSS,
  its share of the pages it maps; 64 MB resident counting the shared libraries) and 8 to 11
  threads (Python's and Zenoh's runtime), and one TCP connection to the router (a file
  descriptor there). The ceiling is the smallest of: available memory / AGENT_PROCESS_MB;
  the threads the kernel (``kernel.threads-max``, ``kernel.pid_max``) and this user's
  ``RLIMIT_NPROC`` have left / AGENT_THREADS; the router's ``RLIMIT_NOFILE`` less
  FILE_RESERVE; and the protocol's own limit, METRICS_AGENT_LIMIT (a metrics snapshot
  carries every agent's row and must stay under the 1 MiB its receivers accept).
* ``swarm agent --ids A-B``: launch's memory and thread limits (one process per id).
* ``swarm world``: the protocol's limit, and available memory / WORLD_BYTES_PER_AGENT.
* ``swarm eval``: one process; available memory / EVAL_BYTES_PER_AGENT.

Only half the available memory is counted (MEMORY_SHARE): the rest is for everything else
on the machine. ``--force`` skips the check for those who know better.
"""

from __future__ import annotations

import resource
from dataclasses import dataclass
from pathlib import Path

AGENT_PROCESS_MB = 30.0  # [MB] one agent process: measured 23 MB PSS, with a margin
AGENT_THREADS = 12  # threads of one agent process: measured 8 to 11
FILE_RESERVE = 64  # file descriptors of the router that are not agents' connections
EVAL_BYTES_PER_AGENT = 4096  # [bytes] swarm eval: measured 3.4 KB (61 MB at 2,000, 123 MB at 20,000)
WORLD_BYTES_PER_AGENT = 16384  # [bytes] the world: eval's share plus its per-agent queues and views
METRICS_BYTES_PER_AGENT = 75  # [bytes] an agent's row in the metrics snapshot (docs/protocol.md)
METRICS_AGENT_LIMIT = (1 << 20) // METRICS_BYTES_PER_AGENT  # 13,981: the snapshot stays under 1 MiB
MEMORY_SHARE = 0.5  # of the available memory, what a run may take


@dataclass(frozen=True)
class Machine:
    """What this machine has left now (each None when it cannot be read)."""

    available_bytes: int | None  #: MemAvailable, or the cgroup's memory.max less its use
    threads_left: int | None  #: before the kernel's or this user's thread limit
    open_files: int | None  #: RLIMIT_NOFILE (soft) of this process, which the router inherits

    @classmethod
    def now(cls) -> "Machine":
        return cls(_available_memory(), _threads_left(), _soft_limit(resource.RLIMIT_NOFILE))


@dataclass(frozen=True)
class Ceiling:
    agents: int
    reason: str  #: what sets it, with the figures


def ceiling(command: str, machine: Machine | None = None) -> Ceiling | None:
    """The most agents ``command`` (launch, world or eval) can run; None for a command
    without one."""
    machine = Machine.now() if machine is None else machine
    limits: list[Ceiling] = []
    memory = None if machine.available_bytes is None else machine.available_bytes * MEMORY_SHARE
    if command in ("launch", "agent"):  # agent: `swarm agent --ids A-B`, one process per id
        if command == "launch":
            limits.append(Ceiling(METRICS_AGENT_LIMIT, _protocol_reason()))
        if memory is not None:
            limits.append(Ceiling(int(memory // (AGENT_PROCESS_MB * 1e6)),
                                  f"one agent process takes about {AGENT_PROCESS_MB:g} MB and half of the "
                                  f"{_gb(machine.available_bytes)} of memory available is "
                                  f"{_gb(memory)}"))
        if machine.threads_left is not None:
            limits.append(Ceiling(machine.threads_left // AGENT_THREADS,
                                  f"one agent process runs up to {AGENT_THREADS} threads and the "
                                  f"kernel and this user's limits leave {machine.threads_left:,}"))
        if machine.open_files is not None and command == "launch":
            limits.append(Ceiling(max(machine.open_files - FILE_RESERVE, 0),
                                  f"the router holds one connection per agent and may open "
                                  f"{machine.open_files:,} files (ulimit -n)"))
    elif command == "world":
        limits.append(Ceiling(METRICS_AGENT_LIMIT, _protocol_reason()))
        if memory is not None:
            limits.append(Ceiling(int(memory // WORLD_BYTES_PER_AGENT),
                                  f"the world takes about {WORLD_BYTES_PER_AGENT // 1024} KB per agent and "
                                  f"half of the {_gb(machine.available_bytes)} available is {_gb(memory)}"))
    elif command == "eval":
        if memory is not None:
            limits.append(Ceiling(int(memory // EVAL_BYTES_PER_AGENT),
                                  f"eval takes about {EVAL_BYTES_PER_AGENT // 1024} KB per agent and half "
                                  f"of the {_gb(machine.available_bytes)} available is {_gb(memory)}"))
    else:
        return None
    return min(limits, key=lambda c: c.agents) if limits else None


def check_agents(command: str | None, agents: int | None, force: bool = False,
                 machine: Machine | None = None, what: str = "--agents") -> None:
    """:class:`UsageError` (exit 2) when ``agents`` is above ``command``'s ceiling, unless
    ``force``."""
    from swarm.errors import UsageError

    if agents is None or force or command is None:
        return
    limit = ceiling(command, machine)
    if limit is not None and agents > limit.agents:
        raise UsageError(f"{what} {agents:,} is more than `swarm {command}` can run on this machine: "
                         f"at most {limit.agents:,}, since {limit.reason}; pass fewer, or --force "
                         "to try anyway")


def _protocol_reason() -> str:
    return (f"a metrics snapshot carries a row of about {METRICS_BYTES_PER_AGENT} bytes per agent "
            "and its receivers accept at most 1 MiB")


def _gb(n: float | None) -> str:
    return "?" if n is None else f"{n / 1e9:.1f} GB"


def _available_memory() -> int | None:
    available = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                available = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:  # a container's own limit (cgroup v2), when it is lower
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit != "max":
            used = int(Path("/sys/fs/cgroup/memory.current").read_text())
            left = max(int(limit) - used, 0)
            available = left if available is None else min(available, left)
    except (OSError, ValueError):
        pass
    return available


def _threads_left() -> int | None:
    """Threads that may still start: the kernel's limits less the threads that exist now
    (all users': /proc/loadavg counts them), and this user's RLIMIT_NPROC less the same
    count (an upper bound on this user's own)."""
    try:
        running = int(Path("/proc/loadavg").read_text().split()[3].split("/")[1])
    except (OSError, ValueError, IndexError):
        return None
    limits = [_soft_limit(resource.RLIMIT_NPROC)]
    for name in ("threads-max", "pid_max"):
        try:
            limits.append(int(Path(f"/proc/sys/kernel/{name}").read_text()))
        except (OSError, ValueError):
            pass
    known = [limit for limit in limits if limit is not None]
    return max(min(known) - running, 0) if known else None


def _soft_limit(which: int) -> int | None:
    soft, _ = resource.getrlimit(which)
    return None if soft == resource.RLIM_INFINITY else int(soft)

