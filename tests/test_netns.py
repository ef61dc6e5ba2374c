"""A run across a real network (deploy/netns): the router, the world and the agents each in
a Linux network namespace of their own, joined by veth pairs.

* swap 4 in lockstep, once straight to the router across the veths and once through the
  userspace delay relay (20 ms each way on every link: a tick's view and action cross two
  links each, so a tick takes 4 x 20 = 80 ms);
* the same through the relay with the agents on Zenoh over UDP and 5 % of the packets on
  their link dropped by iptables (real loss: Zenoh does not resend on UDP), switched on
  once every agent has joined;
* tc netem delay, where the kernel has it.

Root only: skipped when not root or when namespaces cannot be made; the loss test also
when iptables is missing, the netem test when netem is. The relay alone is tested first, on
loopback, everywhere. Every namespace and process is the
test's own, and none is left afterwards, whatever happened.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from cli_support import REPO, swarm_env
from runtime_support import Lines, alive, wait_gone

NETNS = REPO / "deploy" / "netns" / "netns.py"
RELAY = REPO / "deploy" / "netns" / "relay.py"
AGENTS = 4
RUN_TIMEOUT = 40.0  # [s] for one scenario, from the first process started to the summary
DELAY_MS = 20.0  # [ms] one way, each link, in the relayed run
# [s] what a tick may take on top of the added delay (2 CPUs, 5 processes); less than the
# 80 ms a second pass through the relays would add
PROCESSING_ALLOWANCE = 0.060


def netns(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, str(NETNS), *args], env=swarm_env(), capture_output=True,
                          text=True, timeout=60)
    if check and done.returncode != 0:
        raise AssertionError(f"netns.py {' '.join(args)} failed ({done.returncode}):\n{done.stderr}")
    return done


def namespaces_with(prefix: str) -> list[str]:
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split()
    return [name for name in listed if name.startswith(f"{prefix}-")]


def load_relay():
    spec = importlib.util.spec_from_file_location("netns_relay", RELAY)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_delay_line_keeps_tcp_order_whatever_the_jitter() -> None:
    relay = load_relay()
    delay = relay.Delay(0.020, 0.015)  # 20 +/- 15 ms
    ordered = relay.DelayLine(delay, random.Random(0), ordered=True)
    dues = [ordered.due(now=0.001 * k) for k in range(200)]  # a chunk every ms
    assert dues == sorted(dues)
    assert all(0.005 <= due - 0.001 * k for k, due in enumerate(dues))
    unordered = relay.DelayLine(delay, random.Random(0), ordered=False)
    dues = [unordered.due(now=0.001 * k) for k in range(200)]
    assert dues != sorted(dues)  # datagrams may overtake each other
    assert all(0.005 <= due - 0.001 * k <= 0.035 for k, due in enumerate(dues))


def test_relay_delays_both_directions_on_loopback() -> None:
    """An echo server behind a 50 ms relay: a round trip takes 100 ms on TCP and UDP, and
    200 small TCP writes come back whole and in order."""
    with socket.socket() as tcp_server, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp_server:
        tcp_server.bind(("127.0.0.1", 0))
        port = tcp_server.getsockname()[1]
        udp_server.bind(("127.0.0.1", port))
        tcp_server.listen()
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            relay_port = s.getsockname()[1]
        relay = subprocess.Popen([sys.executable, str(RELAY), "--listen", f"127.0.0.1:{relay_port}",
                                  "--to", f"127.0.0.1:{port}", "--delay", "50"],
                                 stderr=subprocess.PIPE, text=True)
        try:
            assert relay.stderr.readline().startswith("relay: ready")
            with socket.create_connection(("127.0.0.1", relay_port), timeout=5) as client:
                conn, _ = tcp_server.accept()
                with conn:
                    sent = b"".join(b"%04d" % i for i in range(200))
                    start = time.monotonic()
                    for i in range(200):
                        client.sendall(b"%04d" % i)
                    received = b""
                    while len(received) < len(sent):
                        received += conn.recv(65536)
                    conn.sendall(received)
                    echoed = b""
                    while len(echoed) < len(sent):
                        echoed += client.recv(65536)
                    elapsed = time.monotonic() - start
            assert echoed == sent
            assert 0.100 <= elapsed < 0.300, elapsed
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
                client.settimeout(5)
                start = time.monotonic()
                client.sendto(b"ping", ("127.0.0.1", relay_port))
                data, relay_addr = udp_server.recvfrom(100)
                udp_server.sendto(data, relay_addr)
                assert client.recvfrom(100) == (b"ping", ("127.0.0.1", relay_port))
                elapsed = time.monotonic() - start
            assert 0.100 <= elapsed < 0.300, elapsed
        finally:
            relay.terminate()
            relay.wait(timeout=10)
            relay.stderr.close()


@pytest.fixture(scope="module")
def namespaces_work() -> None:
    """Skip this module unless we are root and may make a network namespace."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    if shutil.which("ip") is None:
        pytest.skip("iproute2's `ip` is not installed")
    probe = f"swtprobe{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot make a network namespace: {made.stderr.strip()}")
    subprocess.run(["ip", "netns", "del", probe], check=True)


@contextlib.contextmanager
def network(prefix: str, *up_args: str) -> Iterator[dict]:
    """``netns.py up PREFIX UP_ARGS``; yields its status; on leaving, ``down`` (then, should
    that fail, the namespaces deleted by hand) and a check that nothing is left."""
    try:
        netns("up", prefix, *up_args)
        yield json.loads(netns("status", prefix, "--json").stdout)
    finally:
        status = netns("status", prefix, "--json", check=False)
        daemons = set()
        if status.returncode == 0:
            report = json.loads(status.stdout)
            daemons = {report["router_pid"], *report["relay_pids"].values()} - {None}
        netns("down", prefix, check=False)
        for name in namespaces_with(prefix):
            subprocess.run(["ip", "netns", "del", name])
        assert namespaces_with(prefix) == [], "netns.py down left namespaces behind"
        assert not wait_gone(daemons, 5.0), "netns.py down left the router or a relay running"


def run_swap(prefix: str, run_id: str, out: Path, *, world_endpoint: str, agent_endpoint: str,
             world_args: tuple[str, ...] = (), on_metrics: Callable[[dict], None] = lambda m: None
             ) -> tuple[dict, dict[str, str]]:
    """Swap of AGENTS agents in lockstep: the agents in ``<prefix>-agents``, the world in
    ``<prefix>-world``, each started with ``netns.py run`` (which execs ``ip netns exec``, so
    the pid is the part's own). Returns the world's summary and the namespace each part ran
    in; kills every part on the way out."""
    started: list[subprocess.Popen] = []
    out.mkdir(parents=True)
    logs = out / "stderr"
    logs.mkdir()

    def start(name: str, namespace: str, argv: list[str], **kwargs) -> subprocess.Popen:
        with open(logs / f"{name}.log", "wb") as err:
            process = subprocess.Popen([sys.executable, str(NETNS), "run", prefix, namespace, "--",
                                        sys.executable, "-m", "swarm", *argv], env=swarm_env(),
                                       stdin=subprocess.DEVNULL, stderr=err, **kwargs)
        started.append(process)
        return process

    def said() -> str:
        return "\n".join(f"{log.name}: {log.read_text(errors='replace').strip()}" for log in sorted(logs.iterdir()))

    def is_summary(line: dict) -> bool:
        on_metrics(line)
        return line.get("type") == "summary"

    try:
        for i in range(AGENTS):
            start(f"agent-{i}", "agents", ["agent", "--run", run_id, "--id", str(i), "--connect", agent_endpoint,
                                           "--wait", "20"], stdout=subprocess.DEVNULL)
        world = start("world", "world", [
            "world", "--scenario", "swap", "--agents", str(AGENTS), "--clock", "lockstep", "--run", run_id,
            "--out", str(out / "run"), "--connect", world_endpoint, "--headless", "--join-timeout", "20",
            *world_args], stdout=subprocess.PIPE, text=True)
        lines = Lines(world.stdout)
        first = lines.wait_for(lambda line: line.get("type") == "metrics", timeout=RUN_TIMEOUT)
        assert first is not None, f"the world said nothing:\n{said()}"
        where = {"world": identify(world.pid), "agent": identify(started[0].pid)}
        summary = lines.wait_for(is_summary, timeout=RUN_TIMEOUT)
        assert summary is not None, f"the world ended without a summary:\n{said()}"
        assert world.wait(timeout=60) == 0, said()  # closing a session through a relay can take a while
        return summary, where
    finally:
        for process in started:
            if process.poll() is None:
                process.send_signal(signal.SIGKILL)
            process.wait(timeout=10)
            if process.stdout is not None:
                process.stdout.close()
        assert not alive({p.pid for p in started})


def identify(pid: int) -> str:
    return subprocess.run(["ip", "netns", "identify", str(pid)], capture_output=True, text=True).stdout.strip()


def direct(status: dict, link: str, proto: str = "tcp") -> str:
    """The router's own endpoint on ``link``, bypassing any relay."""
    router_ip = next(l["router_ip"] for l in status["links"] if l["name"] == link)
    return f"{proto}/{router_ip}:7447"


def assert_safe_and_arrived(summary: dict) -> None:
    assert summary["stop_reason"] == "arrived", summary["stop_reason"]
    assert summary["arrived"] == AGENTS
    assert summary["collisions"] == 0


@pytest.mark.usefixtures("namespaces_work")
def test_swap_across_three_namespaces_direct_and_through_the_delay_relay(tmp_path: Path) -> None:
    prefix = f"swta{os.getpid()}"
    with network(prefix, "--emulator", "relay", "--delay", str(DELAY_MS)) as status:
        assert status["emulator"] == "relay" and set(status["relay_pids"]) == {"world", "agents"}

        plain, where = run_swap(prefix, "netns-direct", tmp_path / "direct",
                                world_endpoint=direct(status, "world"), agent_endpoint=direct(status, "agents"))
        assert where == {"world": f"{prefix}-world", "agent": f"{prefix}-agents"}
        assert_safe_and_arrived(plain)
        assert plain["runtime"]["tick_latency_ms"]["p50"] < 4 * DELAY_MS / 2  # nothing added

        summary, _ = run_swap(prefix, "netns-relayed", tmp_path / "relayed",
                              world_endpoint=status["endpoints"]["world"]["tcp"],
                              agent_endpoint=status["endpoints"]["agents"]["tcp"])
        assert_safe_and_arrived(summary)
        # A tick: view world -> router -> agent, action agent -> router -> world; 4 links.
        tick_delay = 4 * DELAY_MS / 1e3  # [s]
        p50 = summary["runtime"]["tick_latency_ms"]["p50"] / 1e3
        assert tick_delay <= p50 <= tick_delay + PROCESSING_ALLOWANCE, p50
        assert summary["wall_time"] >= summary["ticks"] * tick_delay
        assert summary["wall_time"] < summary["ticks"] * 2 * tick_delay  # added once, not twice
        # Lockstep waits for every action, so the delay changes the wall time and nothing else.
        assert summary["deadline_misses"] == 0
        assert (summary["ticks"], summary["final_states"]) == (plain["ticks"], plain["final_states"])


@pytest.mark.usefixtures("namespaces_work")
def test_swap_with_packet_loss_on_the_agents_link_over_udp(tmp_path: Path) -> None:
    if shutil.which("iptables") is None:
        pytest.skip("iptables is not installed: the loss on the links needs its statistic match "
                    "(the delay test above does not)")
    prefix = f"swtb{os.getpid()}"
    loss = 0.05
    with network(prefix, "--emulator", "relay", "--delay", str(DELAY_MS)) as status:
        switched_on: list[int] = []

        def lose_packets_once_joined(metrics: dict) -> None:
            # Zenoh does not resend on UDP: a lost declaration (a subscriber, a liveliness
            # token) is lost for good, so the loss starts once every agent has joined (an
            # agent declares its subscribers before its token).
            joined = metrics.get("live") == AGENTS or metrics.get("tick", 0) >= 1
            if not switched_on and joined:
                netns("loss", prefix, str(loss))
                switched_on.append(metrics["tick"])

        summary, _ = run_swap(prefix, "netns-lossy", tmp_path / "lossy",
                              world_endpoint=status["endpoints"]["world"]["tcp"],
                              agent_endpoint=status["endpoints"]["agents"]["udp"],
                              world_args=("--lockstep-deadline", "0.2"), on_metrics=lose_packets_once_joined)
        dropped = json.loads(netns("status", prefix, "--json").stdout)["dropped"]["agents"]
    assert switched_on and switched_on[0] < summary["ticks"] / 2, (switched_on, summary["ticks"])
    assert dropped["inbound"] > 0 and dropped["outbound"] > 0, dropped
    assert summary["deadline_misses"] > 0  # lost views and actions were never resent
    assert_safe_and_arrived(summary)


@pytest.mark.usefixtures("namespaces_work")
def test_swap_with_netem_delay(tmp_path: Path) -> None:
    probe = f"swtnetem{os.getpid()}"
    subprocess.run(["ip", "netns", "add", probe], check=True)
    try:
        has_netem = subprocess.run(["tc", "-n", probe, "qdisc", "add", "dev", "lo", "root", "netem", "delay",
                                    "1ms"], capture_output=True).returncode == 0 if shutil.which("tc") else False
    finally:
        subprocess.run(["ip", "netns", "del", probe], check=True)
    if not has_netem:
        pytest.skip("tc netem is not available (no sch_netem in this kernel); the relay test covers delay")
    prefix = f"swtc{os.getpid()}"
    with network(prefix, "--emulator", "netem", "--delay", str(DELAY_MS)) as status:
        assert status["emulator"] == "netem" and status["relay_pids"] == {}
        summary, _ = run_swap(prefix, "netns-netem", tmp_path / "netem",
                              world_endpoint=status["endpoints"]["world"]["tcp"],
                              agent_endpoint=status["endpoints"]["agents"]["tcp"])
    assert_safe_and_arrived(summary)
    p50 = summary["runtime"]["tick_latency_ms"]["p50"] / 1e3
    assert 4 * DELAY_MS / 1e3 <= p50 <= 4 * DELAY_MS / 1e3 + PROCESSING_ALLOWANCE, p50
