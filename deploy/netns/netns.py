"""A real network for a swarm run: the router, the world and groups of agents in Linux
network namespaces of their own, joined by veth pairs, with delay and loss on the links.
Root only; see README.md next to this file.

    python deploy/netns/netns.py up demo --delay 20 --loss 0.05    # namespaces, router, relays
    python deploy/netns/netns.py status demo                        # addresses, endpoints, drops
    python deploy/netns/netns.py run demo agents -- python -m swarm agent --id 0 --connect {udp}
    python deploy/netns/netns.py loss demo 0.1                      # change the loss at any time
    python deploy/netns/netns.py down demo                          # every process and namespace

``up`` makes ``<prefix>-router``, ``<prefix>-world`` and ``<prefix>-agents`` (or
``<prefix>-agents-1`` .. ``-K`` with ``--agent-groups K``), one veth pair from the router's
namespace to each of the others (link k is 10.77.k.0/24: the router's side .1, the other .2),
and starts ``swarm router`` in the router's namespace on tcp and udp port 7447.

Delay and loss: where ``tc qdisc add ... netem`` works, netem on both ends of each link.
Where it does not (no ``sch_netem``), delay comes from ``relay.py`` (one per link, in the
router's namespace, on the router's side address, port 7448, forwarding to the router) and
loss from iptables' ``statistic`` match: a DROP rule on the *ingress* of both ends of each
agents' link (a DROP on egress makes the sender's ``sendto`` fail with EPERM, which Zenoh
takes for a broken link; a real wire never tells the sender).

``run`` replaces ``{tcp}`` and ``{udp}`` in the command with the endpoint that clients in
that namespace should use (through the relay when there is one) and execs it there.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

STATE_ROOT = Path("/run/swarm-netns")  # one directory per prefix: state.json and logs/
RELAY = Path(__file__).resolve().with_name("relay.py")
ROUTER_PORT = 7447  # the router's tcp and udp port in its namespace
RELAY_PORT = 7448  # the relays' tcp and udp port on the router's side of each link
PEER_DEV = "to-router"  # the veth end in a world's or agents' namespace
LOSS_CHAIN = "swarm-loss"
START_TIMEOUT = 30.0  # [s] for the router and the relays to say they are ready (a loaded host is slow)
STOP_GRACE = 3.0  # [s] from SIGTERM to SIGKILL in `down`
PREFIX_RE = re.compile(r"[A-Za-z0-9_]{1,20}")
SUBNET_RE = re.compile(r"(25[0-5]|2[0-4]\d|1?\d?\d)\.(25[0-5]|2[0-4]\d|1?\d?\d)")


class NetnsError(Exception):
    """Something the user can fix; the message says what."""


# --- the layout ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Link:
    """The veth pair from the router's namespace to one other namespace."""

    name: str  # "world", "agents" or "agents-K"
    namespace: str
    router_ip: str  # the router's side
    peer_ip: str  # the world's or agents' side
    prefix_len: int = 24

    @property
    def router_dev(self) -> str:
        return f"to-{self.name}"  # at most 15 characters: "to-agents-99"

    @property
    def lossy(self) -> bool:
        return self.name.startswith("agents")


@dataclass
class State:
    """What ``up`` built; saved as STATE_ROOT/<prefix>/state.json for the other commands."""

    prefix: str
    links: list[Link]
    emulator: str  # "none", "netem" or "relay"
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    router_pid: int | None = None
    relay_pids: dict[str, int] = field(default_factory=dict)

    @property
    def router_namespace(self) -> str:
        return f"{self.prefix}-router"

    @property
    def namespaces(self) -> list[str]:
        return [self.router_namespace, *(link.namespace for link in self.links)]

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        names = ", ".join(["router", *(link.name for link in self.links)])
        raise NetnsError(f"no namespace {name!r} in {self.prefix}; pick one of {names}")

    def endpoint(self, name: str, proto: str) -> str:
        """The endpoint a client in namespace ``name`` connects to: the relay when there is
        one, else the router itself."""
        if name == "router":
            return f"{proto}/127.0.0.1:{ROUTER_PORT}"
        link = self.link(name)
        port = RELAY_PORT if name in self.relay_pids else ROUTER_PORT
        return f"{proto}/{link.router_ip}:{port}"

    def save(self) -> None:
        directory(self.prefix).mkdir(parents=True, exist_ok=True)
        data = asdict(self)
        (directory(self.prefix) / "state.json").write_text(json.dumps(data, indent=2) + "\n")

    @classmethod
    def load(cls, prefix: str) -> "State":
        path = directory(prefix) / "state.json"
        if not path.is_file():
            raise NetnsError(f"{prefix} is not up (no {path}); run `netns.py up {prefix}` first")
        data = json.loads(path.read_text())
        data["links"] = [Link(**link) for link in data["links"]]
        return cls(**data)


def directory(prefix: str) -> Path:
    return STATE_ROOT / prefix


def layout(prefix: str, agent_groups: int, subnet: str) -> list[Link]:
    """The links for a world and ``agent_groups`` groups of agents; link k (from 1) is
    ``<subnet>.k.0/24``."""
    names = ["world"] + (["agents"] if agent_groups == 1 else
                         [f"agents-{k}" for k in range(1, agent_groups + 1)])
    return [Link(name, f"{prefix}-{name}", f"{subnet}.{k}.1", f"{subnet}.{k}.2")
            for k, name in enumerate(names, start=1)]


# --- running commands ----------------------------------------------------------------------

def sh(*argv: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``argv``; a failure raises :class:`NetnsError` with the command's own message."""
    done = subprocess.run(argv, capture_output=True, text=True)
    if check and done.returncode != 0:
        raise NetnsError(f"`{' '.join(argv)}` failed: {(done.stderr or done.stdout).strip()}")
    return done


def in_ns(namespace: str, *argv: str, check: bool = True) -> subprocess.CompletedProcess:
    return sh("ip", "netns", "exec", namespace, *argv, check=check)


def netem_works(namespace: str, dev: str) -> bool:
    """Whether this kernel has ``sch_netem`` (tried on ``dev``, then removed)."""
    done = sh("tc", "-n", namespace, "qdisc", "add", "dev", dev, "root", "netem", "delay", "1ms",
              check=False) if shutil.which("tc") else None
    if done is None or done.returncode != 0:
        return False
    sh("tc", "-n", namespace, "qdisc", "del", "dev", dev, "root")
    return True


def iptables_works(namespace: str) -> bool:
    return shutil.which("iptables") is not None and \
        in_ns(namespace, "iptables", "-w", "-L", "INPUT", "-n", check=False).returncode == 0


def start_daemon(state: State, name: str, namespace: str, argv: list[str], ready: str) -> int:
    """Start ``argv`` in ``namespace`` in a session of its own (output in logs/<name>.log);
    wait until its log contains ``ready``; return its pid."""
    logs = directory(state.prefix) / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    log_path = logs / f"{name}.log"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("SWARM_PARENT_PID", None)  # it outlives this command
    with open(log_path, "ab") as log:
        process = subprocess.Popen(["ip", "netns", "exec", namespace, *argv], stdin=subprocess.DEVNULL,
                                   stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    deadline = time.monotonic() + START_TIMEOUT
    while ready not in log_path.read_text(errors="replace"):
        if process.poll() is not None:
            raise NetnsError(f"{name} exited ({process.returncode}) before it was ready; "
                             f"{log_path} says:\n{log_path.read_text(errors='replace').strip()}")
        if time.monotonic() > deadline:
            raise NetnsError(f"{name} was not ready within {START_TIMEOUT:g} s; see {log_path}")
        time.sleep(0.05)
    return process.pid


# --- the commands --------------------------------------------------------------------------

def up(prefix: str, *, agent_groups: int = 1, subnet: str = "10.77", delay_ms: float = 0.0,
       jitter_ms: float = 0.0, loss: float = 0.0, emulator: str = "auto") -> State:
    """Build the namespaces and links, start the router (and the relays); on any failure
    tear down what was built."""
    check_prefix(prefix)
    if not SUBNET_RE.fullmatch(subnet):
        raise NetnsError(f"--subnet {subnet!r}: give the first two octets, e.g. 10.77")
    if not 1 <= agent_groups <= 99:
        raise NetnsError(f"--agent-groups must be 1 to 99, got {agent_groups}")
    if delay_ms < 0 or jitter_ms < 0 or not 0 <= loss < 1:
        raise NetnsError("--delay and --jitter must be 0 or more ms and --loss in [0, 1)")
    taken = set(existing_namespaces(prefix))
    if taken:
        raise NetnsError(f"namespaces {', '.join(sorted(taken))} exist; run "
                         f"`netns.py down {prefix}` first or pick another prefix")
    state = State(prefix, layout(prefix, agent_groups, subnet), "none", delay_ms, jitter_ms, loss)
    try:
        make_links(state)
        state.emulator = choose_emulator(state, emulator)
        state.save()
        state.router_pid = start_daemon(
            state, "router", state.router_namespace,
            [sys.executable, "-m", "swarm", "router", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}",
             "--listen", f"udp/0.0.0.0:{ROUTER_PORT}"], ready="swarm router: up")
        if state.emulator == "relay" and (delay_ms > 0 or jitter_ms > 0):
            for k, link in enumerate(state.links):
                state.relay_pids[link.name] = start_daemon(
                    state, f"relay-{link.name}", state.router_namespace,
                    [sys.executable, str(RELAY), "--listen", f"{link.router_ip}:{RELAY_PORT}",
                     "--to", f"127.0.0.1:{ROUTER_PORT}", "--delay", str(delay_ms),
                     "--jitter", str(jitter_ms), "--seed", str(k)], ready="relay: ready")
        set_loss(state, loss)
        state.save()
    except BaseException:
        down(prefix)
        raise
    return state


def make_links(state: State) -> None:
    router = state.router_namespace
    for namespace in state.namespaces:
        sh("ip", "netns", "add", namespace)
        sh("ip", "-n", namespace, "link", "set", "lo", "up")
    for link in state.links:
        # Made inside the namespaces, so the names never meet in the host's namespace.
        sh("ip", "link", "add", link.router_dev, "netns", router, "type", "veth",
           "peer", "name", PEER_DEV, "netns", link.namespace)
        for namespace, dev, ip in ((router, link.router_dev, link.router_ip),
                                   (link.namespace, PEER_DEV, link.peer_ip)):
            sh("ip", "-n", namespace, "addr", "add", f"{ip}/{link.prefix_len}", "dev", dev)
            sh("ip", "-n", namespace, "link", "set", dev, "up")


def choose_emulator(state: State, wanted: str, *, needed: bool = False) -> str:
    """"none" when there is nothing to emulate (no delay, no loss, not ``needed``); else
    netem where the kernel has it ("auto" or "netem"), else "relay": relay.py for delay and
    iptables for loss."""
    nothing = state.delay_ms == 0 and state.jitter_ms == 0 and state.loss == 0 and not needed
    if nothing and wanted == "auto":
        return "none"
    first = state.links[0]
    if wanted in ("auto", "netem") and netem_works(first.namespace, PEER_DEV):
        return "netem"
    if wanted == "netem":
        raise NetnsError("tc netem is not available here (no sch_netem in this kernel); "
                         "use --emulator relay")
    return "relay"


def set_loss(state: State, loss: float) -> None:
    """Drop each packet on the agents' links with probability ``loss``, both directions:
    with netem, by rewriting every link's netem qdisc (its delay too); else by the iptables
    rules of :func:`loss_points` (not touched while there never was any loss, so a delay
    alone does not need iptables)."""
    if not 0 <= loss < 1:
        raise NetnsError(f"loss must be a probability in [0, 1), got {loss:g}")
    if state.emulator == "none" and loss > 0:  # `up` had nothing to emulate; now it has
        state.emulator = choose_emulator(state, "auto", needed=True)
    if state.emulator == "netem":
        for link in state.links:
            for namespace, dev in ((state.router_namespace, link.router_dev), (link.namespace, PEER_DEV)):
                sh("tc", "-n", namespace, "qdisc", "replace", "dev", dev, "root", "netem",
                   "delay", f"{state.delay_ms:g}ms", f"{state.jitter_ms:g}ms",
                   "loss", f"{100 * loss if link.lossy else 0:g}%")
    elif state.emulator == "relay" and (loss > 0 or state.loss > 0):
        if not iptables_works(state.router_namespace):
            raise NetnsError("loss needs iptables here (tc netem is missing): install it, e.g. "
                             "`apt-get install -y iptables`")
        for namespace, dev, chain in loss_points(state):
            if in_ns(namespace, "iptables", "-w", "-n", "-L", chain, check=False).returncode != 0:
                in_ns(namespace, "iptables", "-w", "-N", chain)
                in_ns(namespace, "iptables", "-w", "-A", "INPUT", "-i", dev, "-j", chain)
            in_ns(namespace, "iptables", "-w", "-F", chain)
            if loss > 0:
                in_ns(namespace, "iptables", "-w", "-A", chain, "-m", "statistic", "--mode", "random",
                      "--probability", f"{loss:.6f}", "-j", "DROP")
    state.loss = loss
    state.save()


def loss_points(state: State) -> list[tuple[str, str, str]]:
    """(namespace, device, chain) of each ingress where the agents' links lose packets: the
    agents' side (router -> agents) and the router's side (agents -> router)."""
    points = []
    for link in state.links:
        if link.lossy:
            points.append((link.namespace, PEER_DEV, LOSS_CHAIN))
            points.append((state.router_namespace, link.router_dev, f"{LOSS_CHAIN}-{link.name}"))
    return points


def dropped(state: State) -> dict[str, dict[str, int]]:
    """Packets dropped so far per agents' link, as {"agents": {"inbound": n, "outbound": m}}:
    inbound towards the agents' namespace, outbound from it."""
    out: dict[str, dict[str, int]] = {}
    if state.emulator != "relay" or not shutil.which("iptables"):
        return out
    for namespace, _dev, chain in loss_points(state):
        done = in_ns(namespace, "iptables", "-w", "-n", "-v", "-x", "-L", chain, check=False)
        packets = sum(int(line.split()[0]) for line in done.stdout.splitlines()
                      if line.split()[2:3] == ["DROP"])
        if namespace == state.router_namespace:
            out.setdefault(chain.removeprefix(f"{LOSS_CHAIN}-"), {})["outbound"] = packets
        else:
            out.setdefault(namespace.removeprefix(f"{state.prefix}-"), {})["inbound"] = packets
    return out


def status(prefix: str) -> dict:
    state = State.load(prefix)
    live = set(sh("ip", "netns", "list").stdout.split())
    return {
        **asdict(state),
        "namespaces_present": [ns for ns in state.namespaces if ns in live],
        "router_alive": pid_alive(state.router_pid),
        "relays_alive": {name: pid_alive(pid) for name, pid in state.relay_pids.items()},
        "endpoints": {name: {p: state.endpoint(name, p) for p in ("tcp", "udp")}
                      for name in ["router", *(link.name for link in state.links)]},
        "dropped": dropped(state),
    }


def describe(report: dict) -> str:
    """``status`` as text for a person."""
    lines = [f"{report['prefix']}: emulator {report['emulator']}, delay {report['delay_ms']:g} ms "
             f"+/- {report['jitter_ms']:g} ms on every link, loss {report['loss']:g} on the agents' links",
             f"router    {report['prefix']}-router  pid {report['router_pid']} "
             f"({'alive' if report['router_alive'] else 'GONE'})  tcp+udp 0.0.0.0:{ROUTER_PORT}"]
    for link in report["links"]:
        name = link["name"]
        relay = report["relay_pids"].get(name)
        drops = report["dropped"].get(name)
        lines.append(
            f"{name:<9} {link['namespace']}  {link['peer_ip']} <-> {link['router_ip']}  connect to "
            f"{report['endpoints'][name]['tcp']} (or udp/...)"
            + (f"  relay pid {relay}" if relay else "")
            + (f"  dropped {drops.get('inbound', 0)} inbound, {drops.get('outbound', 0)} outbound"
               if drops else ""))
    return "\n".join(lines)


def run(prefix: str, name: str, argv: list[str]) -> None:
    """Exec ``argv`` in namespace ``<prefix>-<name>`` with ``{tcp}``/``{udp}`` filled in."""
    state = State.load(prefix)
    if not argv:
        raise NetnsError("run needs a command after `--`")
    namespace = state.router_namespace if name == "router" else state.link(name).namespace
    filled = [a.replace("{tcp}", state.endpoint(name, "tcp")).replace("{udp}", state.endpoint(name, "udp"))
              for a in argv]
    os.execvp("ip", ["ip", "netns", "exec", namespace, *filled])


def down(prefix: str) -> list[str]:
    """Stop every process in the namespaces of ``prefix``, delete them and the state;
    returns the namespaces deleted. Safe to run twice."""
    check_prefix(prefix)
    namespaces = existing_namespaces(prefix)
    pids = {int(p) for ns in namespaces
            for p in sh("ip", "netns", "pids", ns, check=False).stdout.split()}
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in pids:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + STOP_GRACE
        while (pids := {p for p in pids if pid_alive(p)}) and time.monotonic() < deadline:
            time.sleep(0.05)
        if not pids:
            break
    for namespace in namespaces:
        sh("ip", "netns", "del", namespace)
    shutil.rmtree(directory(prefix), ignore_errors=True)
    return namespaces


def existing_namespaces(prefix: str) -> list[str]:
    """The namespaces named as ``up`` names them for ``prefix``, however they got there."""
    pattern = re.compile(rf"{re.escape(prefix)}-(router|world|agents(-\d+)?)")
    listed = sh("ip", "netns", "list").stdout.split()  # "name (id: 3)" -> name, "(id:", "3)"
    return [name for name in listed if pattern.fullmatch(name)]


def check_prefix(prefix: str) -> None:
    if not PREFIX_RE.fullmatch(prefix):
        raise NetnsError(f"prefix {prefix!r}: use 1 to 20 letters, digits or underscores")


def pid_alive(pid: int | None) -> bool:
    """Whether ``pid`` runs (a zombie counts as gone)."""
    if pid is None:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


# --- the command line ----------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="netns.py", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("up", help="make the namespaces and links, start the router (and relays)")
    p.add_argument("prefix")
    p.add_argument("--agent-groups", type=int, default=1, metavar="K",
                   help="namespaces for agents: <prefix>-agents, or -agents-1 .. -K (default 1)")
    p.add_argument("--delay", type=float, default=0.0, metavar="MS",
                   help="one-way delay on every link, each direction [ms] (default 0)")
    p.add_argument("--jitter", type=float, default=0.0, metavar="MS",
                   help="uniform spread of the delay, +/- [ms] (default 0)")
    p.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="probability that a packet on an agents' link is lost, each direction (default 0)")
    p.add_argument("--emulator", choices=("auto", "netem", "relay"), default="auto",
                   help="netem where the kernel has it (auto), or force one (default auto)")
    p.add_argument("--subnet", default="10.77", metavar="A.B",
                   help="link k is A.B.k.0/24 (default 10.77)")
    p = sub.add_parser("loss", help="set the loss on the agents' links (0 to clear)")
    p.add_argument("prefix")
    p.add_argument("probability", type=float)
    p = sub.add_parser("status", help="what is up: namespaces, addresses, endpoints, drops")
    p.add_argument("prefix")
    p.add_argument("--json", action="store_true", help="as one JSON object")
    p = sub.add_parser("run", help="run a command in one namespace; {tcp} and {udp} become "
                                   "the endpoint to connect to from there")
    p.add_argument("prefix")
    p.add_argument("name", help="router, world, agents or agents-K")
    p.add_argument("argv", nargs=argparse.REMAINDER, help="-- COMMAND ...")
    p = sub.add_parser("down", help="stop every process in the namespaces and delete them")
    p.add_argument("prefix")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if os.geteuid() != 0:
            raise NetnsError("network namespaces need root: run this with sudo")
        if args.command == "up":
            state = up(args.prefix, agent_groups=args.agent_groups, subnet=args.subnet,
                       delay_ms=args.delay, jitter_ms=args.jitter, loss=args.loss, emulator=args.emulator)
            print(describe(status(state.prefix)))
        elif args.command == "loss":
            set_loss(State.load(args.prefix), args.probability)
        elif args.command == "status":
            report = status(args.prefix)
            print(json.dumps(report) if args.json else describe(report))
        elif args.command == "run":
            run(args.prefix, args.name, args.argv[1:] if args.argv[:1] == ["--"] else args.argv)
        elif args.command == "down":
            gone = down(args.prefix)
            print(f"deleted {', '.join(gone)}" if gone else f"nothing of {args.prefix} was up")
    except NetnsError as exc:
        print(f"netns.py {args.command}: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
