"""``swarm launch``: a whole run on this machine, every part its own OS process.

    swarm launch --agents 20 --scenario flower
    swarm launch --scenario swap --agents 4 --clock lockstep --headless

It starts a Zenoh router on a free loopback port, the world, and one agent process per
agent (:mod:`swarm.runtime.launcher`), shows the run while it goes (from the world's
metrics on Zenoh, as ``swarm watch`` does), and when the world has written the run
directory it stops every part and prints the summary. Ctrl-C or SIGTERM stop the run early:
the world records "interrupted", every process is gone within a few seconds, and the exit
status is 130 (143). The parts' own output is in ``<run dir>/logs/``.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import Any

from swarm.commands.world import CLOCK_HELP, every_agent_gone
from swarm.options import add_fault_options, add_run_options, add_timing_options
from swarm.viewer.live import add_foxglove_option

MAX_RESTARTS = 5  # per agent: a process that keeps crashing is left dead after that


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "launch", help="run a scenario with a router, a world and N agent processes",
        description="Start a Zenoh router, the world and one OS process per agent on this "
                    "machine, run the scenario to its end, and exit.",
    )
    add_run_options(parser, clock_help=CLOCK_HELP)
    add_timing_options(parser)
    add_fault_options(parser)
    parser.add_argument("--port", type=int, metavar="P",
                        help="the router's TCP port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--restart", action="store_true",
                        help=f"start an agent process again when it dies during the run (at most "
                             f"{MAX_RESTARTS} times each); it rejoins and drives its vehicle on. A "
                             "world that dies is resumed from its log (swarm world --resume)")
    parser.add_argument("--secure", action="store_true",
                        help="fresh credentials for every part in <run dir>/secure/; the router "
                             "admits only them and lets each do only its own job (deploy/README.md)")
    parser.add_argument("--echo-agents", action="store_true",
                        help="agents that answer every view with a brake without deciding (swarm agent "
                             "--echo): the floor the runtime benchmark measures against")
    add_foxglove_option(parser)


def run(args: argparse.Namespace) -> int:
    from swarm.errors import RunError, UsageError
    from swarm.evaluation import start_run
    from swarm.net.security import INSECURE, secure_setup
    from swarm.options import setup_from_args
    from swarm.rundir import read_summary
    from swarm.runtime import run_registry
    from swarm.runtime.launcher import Launcher, free_port
    from swarm.runtime.observer import Display
    from swarm.runtime.schedule import Schedule
    from swarm.signals import StopRequest
    from swarm.viewer.live import closing, open_viewer

    if args.port is not None and not 1 <= args.port <= 65535:
        raise UsageError(f"--port must be a TCP port 1 to 65535, got {args.port}")
    setup, policy = setup_from_args(args)
    viewer = open_viewer(args.foxglove, "swarm launch")  # before the world: a viewer sees it all
    # The run's setup is written once, here; the world reads it from the run directory
    # (and so does a world resumed after a crash).
    run = start_run(setup, policy, args.out)
    run_id, run_dir, n = run.run_id, run.run_dir.resolve(), run.setup.agents
    schedule = Schedule(list(setup.faults.schedule)) if setup.faults.schedule else None

    with StopRequest() as stop, Launcher(run_dir / "logs") as launcher, contextlib.ExitStack() as stack, \
            closing(viewer):
        port = args.port or free_port()
        secure = secure_setup(run_dir, n, f"tcp/127.0.0.1:{port}") if args.secure else INSECURE
        endpoint = launcher.start_router(port, argv=secure.argv("router"))
        registered = run_registry.register(run_id, endpoint, run_dir, secure.config("observer"))
        stack.callback(run_registry.unregister, registered)
        print(f"swarm launch: run {run_id}; watch with: swarm watch --run {run_id} --connect {endpoint}"
              + (f" --zenoh-config {secure.config('observer')}" if args.secure else "")
              + (" (or plain `swarm watch` on this machine)" if registered is not None else ""),
              file=sys.stderr, flush=True)
        world_argv = ["--connect", endpoint, *secure.argv("world")]
        launcher.start("world", ["world", "--run-dir", str(run_dir), *world_argv])
        # The world injects the faults on both directions; the agents need no fault options.
        agent_argv = {f"agent-{i}": ["agent", "--run", run_id, "--id", str(i), "--connect", endpoint,
                                     *secure.argv(f"agent-{i}"), *(["--echo"] if args.echo_agents else [])]
                      for i in range(n)}
        for name, argv in agent_argv.items():
            launcher.start(name, argv)
        resume_argv = {"world": ["world", "--resume", str(run_dir), *world_argv]}
        restarter = _Restarter(launcher, {**agent_argv, **resume_argv}, run_dir) if args.restart else None
        display = Display(args.headless)
        with display:
            outcome = _watch(args, launcher, endpoint, run_id, stop, display, restarter,
                             _ProcessFaults(launcher, schedule) if schedule is not None else None,
                             secure.config("observer"), viewer)
            if outcome != "world exited":
                launcher.stop_all()
        world = launcher.children["world"]
        if outcome == "router failed":
            raise RunError(f"the router failed (see {run_dir / 'logs'}):\n"
                           f"{launcher.children['router'].tail()}")
        summary = read_summary(run_dir)
        agents_gone = summary is not None and every_agent_gone(summary)
        if outcome == "world exited" and _resumable(world, run_dir) and not stop.requested:
            raise RunError(f"the world exited with status {world.returncode} and no world was resumed "
                           f"within the agents' {AGENT_WORLD_TIMEOUT:g} s; `swarm world --resume {run_dir}` "
                           f"needs a router and the agents: run the parts by hand (docs/protocol.md)")
        if (world.returncode not in (0, 130, 143, None) and not stop.requested and not agents_gone
                and outcome != "resumed by hand"):
            raise RunError(f"the world failed (see {run_dir / 'logs'}):\n{world.tail()}")
        if outcome.startswith("agent failed"):
            raise RunError(f"{outcome}; see {run_dir / 'logs'}")
        if summary is not None and viewer is not None:
            viewer.end(summary)
    if summary is None and stop.requested:  # stopped before the world began, or while none was up
        print(f"swarm launch: interrupted; no world wrote a summary (see {run_dir})", file=sys.stderr)
        return stop.exit_status
    if summary is None:
        raise RunError(f"the run ended without a summary; see {run_dir / 'logs'}")
    display.end(summary, run_dir)
    if stop.requested:
        print(f"swarm launch: interrupted; wrote what exists to {run_dir}", file=sys.stderr)
    elif agents_gone:
        print(f"swarm launch: the run ended with every agent gone ({summary['agents']} of "
              f"{summary['agents']}): nothing drove the vehicles at the end; see "
              f"{run_dir / 'logs'}", file=sys.stderr)
        return 1
    return stop.exit_status


class _Restarter:
    """``--restart``: agents that die while the run goes on are started again; a world that
    dies is started again with ``--resume`` (it continues from its log)."""

    def __init__(self, launcher: Any, argv: dict[str, list[str]], run_dir: Any) -> None:
        self.launcher, self.argv, self.run_dir = launcher, argv, run_dir
        self.restarts: dict[str, int] = {}

    def world_resumed(self) -> bool:
        """Resume the world if it died (not if it ended or was stopped); whether it did."""
        from swarm.rundir import SUMMARY_FILE

        world = self.launcher.children["world"]
        if world.returncode in (None, 0, 130, 143) or self.restarts.get("world", 0) >= MAX_RESTARTS:
            return False
        if (self.run_dir / SUMMARY_FILE).exists():
            return False  # it ended and wrote its summary (exit 1: every agent was gone)
        self.restarts["world"] = self.restarts.get("world", 0) + 1
        world.log.write(f"--- swarm launch: the world exited with status {world.returncode}; "
                        "resuming it from its log ---\n".encode())
        world.log.close()
        self.launcher.start("world", self.argv["world"])
        return True

    def check(self) -> None:
        for child in self.launcher.exited("agent-"):
            if child.returncode == 0 or self.restarts.get(child.name, 0) >= MAX_RESTARTS:
                continue  # it ended with the run, or it keeps crashing
            self.restarts[child.name] = self.restarts.get(child.name, 0) + 1
            child.log.write(f"--- swarm launch: exited with status {child.returncode}; restart "
                            f"{self.restarts[child.name]} of {MAX_RESTARTS} ---\n".encode())
            child.log.close()
            self.launcher.start(child.name, self.argv[child.name])


class _ProcessFaults:
    """The process faults of a ``--faults`` schedule (kill, pause, kill_world), carried out
    when the world's metrics say their simulated time has come."""

    def __init__(self, launcher: Any, schedule: Any) -> None:
        import signal as _signal

        self.launcher, self.schedule, self.signal = launcher, schedule, _signal
        self.resume_at: list[tuple[float, list[str]]] = []  # (wall time, paused agents)

    def step(self, sim_time: float | None) -> None:
        import time

        now = time.monotonic()
        for at, names in [r for r in self.resume_at if r[0] <= now]:
            for name in names:
                self.launcher.signal(name, self.signal.SIGCONT)
            self.resume_at.remove((at, names))
        if sim_time is None:
            return
        for fault in self.schedule.due(sim_time):
            names = [f"agent-{i}" for i in fault.agents]
            if fault.kind == "kill":
                for name in names:
                    self.launcher.signal(name, self.signal.SIGKILL)
            elif fault.kind == "pause":
                for name in names:
                    self.launcher.signal(name, self.signal.SIGSTOP)
                self.resume_at.append((now + fault.duration, names))
            elif fault.kind == "kill_world":
                self.launcher.signal("world", self.signal.SIGKILL)


AGENT_WORLD_TIMEOUT = 60.0  # [s] `swarm agent --world-timeout`'s default, which launch keeps


def _resumable(world: Any, run_dir: Any) -> bool:
    """Whether the world died mid-run (killed or crashed: no summary written), so that
    `swarm world --resume` can continue it."""
    from swarm.rundir import SUMMARY_FILE

    return world.returncode not in (0, 130, 143) and not (run_dir / SUMMARY_FILE).exists()


def _wait_for_a_resume(world: Any, run_dir: Any, endpoint: str, config_file: Any) -> float:
    """Without --restart, a world that died leaves the router and the agents up and says how
    to resume it (docs/protocol.md, "Resume and restart"); when the waiting began."""
    import time

    secure = f" --zenoh-config {config_file.parent / 'world.json5'}" if config_file is not None else ""
    print(f"swarm launch: the world exited with status {world.returncode} (see {world.log_path}); "
          f"the router and the agents stay up. Resume the run from another terminal within "
          f"{AGENT_WORLD_TIMEOUT:g} s (the agents' --world-timeout) with\n"
          f"    swarm world --resume {run_dir} --connect {endpoint}{secure}\n"
          "or press Ctrl-C to end the launch.", file=sys.stderr, flush=True)
    return time.monotonic()


DRAIN_TIMEOUT = 2.0  # [s] for a world's last messages, once it has exited


def _drain(feed: Any, display: Any, viewer: Any = None, timeout: float = DRAIN_TIMEOUT) -> None:
    """Show what ``feed`` still delivers of a world that exited (its final metrics, the
    Foxglove viewer's last ticks) until the run's summary, its last message, arrives; at
    most ``timeout`` [s]."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        update = feed.poll(0.05)
        display.show(update.snapshot)
        if viewer is not None:
            viewer.show(update)
        if update.summary is not None:
            return


def _watch(args: argparse.Namespace, launcher: Any, endpoint: str, run_id: str, stop: Any,
           display: Any, restarter: _Restarter | None = None, faults: _ProcessFaults | None = None,
           config_file: Any = None, viewer: Any = None) -> str:
    """Show the run until it ends (``config_file``: the observer's json5 of a secure run;
    ``viewer``: the Foxglove viewer, if any); returns "world exited", "stopped", "router
    failed", "agent failed: ..." or "resumed by hand" (the world died without --restart and
    was resumed from another terminal, which ended the run)."""
    from swarm.net.config import ZenohOptions, build_config, open_session
    from swarm.runtime.observer import RunFeed

    from swarm.rundir import SUMMARY_FILE

    conf = build_config(ZenohOptions(connect=(endpoint,), config_file=config_file), role="client")
    started_stepping = False
    run_dir = launcher.log_dir.parent
    waiting = None  # [s] since when a dead world waits for `swarm world --resume`
    with open_session(conf, "swarm launch") as session, \
            RunFeed(session, run_id, ticks=viewer is not None) as feed:
        summary_seen = False
        while True:
            update = feed.poll(0.1)
            if update.snapshot is not None:
                started_stepping = started_stepping or update.snapshot.get("tick", 0) > 0
            display.show(update.snapshot)
            summary_seen = summary_seen or update.summary is not None
            if viewer is not None:
                viewer.show(update)
            if faults is not None:
                faults.step(None if update.snapshot is None else update.snapshot.get("sim_time"))
            if stop.requested:
                return "stopped"
            world = launcher.children["world"]
            if world.returncode is not None and waiting is None:
                if restarter is not None and restarter.world_resumed():
                    pass
                elif restarter is None and _resumable(world, run_dir):
                    waiting = _wait_for_a_resume(world, run_dir, endpoint, config_file)
                else:
                    if not summary_seen:
                        _drain(feed, display, viewer)
                    return "world exited"
            if waiting is not None:
                if (run_dir / SUMMARY_FILE).exists():
                    return "resumed by hand"  # the world resumed by hand has ended the run
                if len(launcher.exited("agent-")) == sum(n.startswith("agent-") for n in launcher.children):
                    return "world exited"  # no world came back within the agents' --world-timeout
            if launcher.children["router"].returncode is not None:
                return "router failed"
            if restarter is not None and started_stepping:
                restarter.check()
            if not started_stepping:
                failed = [c for c in launcher.exited("agent-") if c.returncode != 0]
                if failed:
                    c = failed[0]
                    return (f"agent failed: {c.name} exited with status {c.returncode} "
                            f"before the run started:\n{c.tail()}")
