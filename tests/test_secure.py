"""Authentication, access control and TLS, with real routers and real processes on loopback:
the router, not the world, keeps an agent to its own keys (deploy/README.md)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import stat
import subprocess
import time

import pytest

from cli_support import REPO, run_swarm, swarm_command, swarm_env
from runtime_support import Lines, free_port, launched, processes_with, zenoh_client
from swarm.net import keys
from swarm.runlog import read_run_log
from swarm.net.security import (
    Credential,
    access_control,
    agent_rules,
    dictionary_text,
    every_agent_rules,
    make_credentials,
)

FORGED = b"forged"  # not a valid message: were it delivered, the world would count it
MAKE_CERTS = REPO / "deploy" / "make_certs.sh"


def _open(config_file, **overrides):
    """A Zenoh session from a json5 file that ``swarm deploy credentials`` wrote."""
    import zenoh

    conf = zenoh.Config.from_file(str(config_file))
    for key, value in overrides.items():
        conf.insert_json5(key.replace("__", "/"), json.dumps(value))
    return zenoh.open(conf)


def _refused(config_file, **overrides) -> bool:
    try:
        session = _open(config_file, **overrides)
    except Exception as exc:  # zenoh's ZError; a bad configuration is not a refusal
        if "Unable to connect" not in str(exc):
            raise
        return True
    session.close()
    return False


# --- the files, by hand ---------------------------------------------------------------

def test_agent_rules_name_only_its_own_keys_and_the_shared_ones():
    by_kind = {}
    for rule in agent_rules(3) + every_agent_rules():
        for message in rule["messages"]:
            by_kind.setdefault((rule["flows"][0], message), set()).update(rule["key_exprs"])
    assert by_kind[("ingress", "put")] == {"swarm/*/agents/3/action", "swarm/*/agents/3/why"}
    assert by_kind[("ingress", "liveliness_token")] == {"swarm/*/alive/agents/3"}
    assert by_kind[("ingress", "declare_subscriber")] == {"swarm/*/agents/3/view", "swarm/*/world/summary"}
    assert by_kind[("ingress", "query")] == {"swarm/*/config"}
    assert ("ingress", "declare_queryable") not in by_kind and ("ingress", "delete") not in by_kind
    acl = access_control(5)
    assert acl["default_permission"] == "deny"
    ids = [r["id"] for r in acl["rules"]]
    assert len(ids) == len(set(ids))
    assert {s["id"] for s in acl["subjects"]} == {"router", "world", "observer", "agents",
                                                  *(f"agent-{i}" for i in range(5))}
    assert acl["subjects"][3]["usernames"] == [f"agent-{i}" for i in range(5)]
    assert all(set(p["rules"]) <= set(ids) for p in acl["policies"])
    observer = next(p for p in acl["policies"] if p["id"] == "observer")
    observer_writes = [r for r in acl["rules"] if r["id"] in observer["rules"] and r["flows"] == ["ingress"]
                       and set(r["messages"]) & {"put", "delete", "reply", "liveliness_token", "declare_queryable"}]
    assert observer_writes == []


def test_credentials_are_random_and_kept_out_of_reprs():
    a, b = make_credentials(2), make_credentials(2)
    assert list(a) == ["router", "world", "observer", "agent-0", "agent-1"]
    assert all(a[k].password != b[k].password and len(a[k].password) >= 32 for k in a)
    assert a["world"].password not in repr(a)
    assert dictionary_text([Credential("world", "pw")]) == "world:pw\n"
    with pytest.raises(ValueError, match="':'"):
        dictionary_text([Credential("a:b", "pw")])


def test_deploy_credentials_writes_owner_only_files(tmp_path):
    out = tmp_path / "creds"
    ran = run_swarm("deploy", "credentials", "--agents", "2", "--out", out, cwd=tmp_path, timeout=30)
    assert ran.returncode == 0, ran.stderr
    names = {p.name for p in out.iterdir()}
    assert names == {"users.txt", "router.json5", "world.json5", "observer.json5", "agent-0.json5",
                     "agent-1.json5"}
    assert stat.S_IMODE(out.stat().st_mode) == 0o700
    assert {stat.S_IMODE(p.stat().st_mode) for p in out.iterdir()} == {0o600}
    agent = json.loads("".join(l for l in (out / "agent-1.json5").read_text().splitlines() if not l.startswith("//")))
    assert agent["transport"]["auth"]["usrpwd"]["user"] == "agent-1"
    assert agent["transport"]["shared_memory"] == {"enabled": False}  # as swarm's defaults
    again = run_swarm("deploy", "credentials", "--agents", "2", "--out", out, cwd=tmp_path, timeout=30)
    assert again.returncode == 2 and "--force" in again.stderr
    ran = run_swarm("deploy", "credentials", "--agents", "2", "--out", tmp_path / "t", "--tls", tmp_path / "none",
                    cwd=tmp_path, timeout=30)
    assert ran.returncode == 2 and "make_certs.sh" in ran.stderr


def test_agent_ids_option_is_checked(tmp_path):
    ran = run_swarm("agent", "--ids", "5-3", cwd=tmp_path, timeout=30)
    assert ran.returncode == 2 and "A-B" in ran.stderr
    ran = run_swarm("agent", "--ids", "0-3", "--zenoh-config", tmp_path / "agent-{id}.json5", cwd=tmp_path,
                    timeout=30)
    assert ran.returncode == 2 and "4 of the 4 agents' files are missing" in ran.stderr


# --- one router on loopback -----------------------------------------------------------

def test_without_credentials_or_with_a_wrong_password_no_session_opens(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    creds = tmp_path / "creds"
    ran = run_swarm("deploy", "credentials", "--agents", "1", "--out", creds, "--listen", endpoint,
                    cwd=tmp_path, timeout=30)
    assert ran.returncode == 0, ran.stderr
    with launched("router", "--zenoh-config", creds / "router.json5", cwd=tmp_path):
        _wait_port(port)
        world = creds / "world.json5"
        assert not _refused(world)  # the right password: admitted
        assert _refused(world, transport__auth__usrpwd={})  # no credentials at all
        assert _refused(world, transport__auth__usrpwd__password="not-the-password")
        assert _refused(world, transport__auth__usrpwd={"user": "stranger", "password": "x"})
        with pytest.raises(Exception, match="Unable to connect"):
            zenoh_client(port, timeout=5)  # the tests' plain client


def _wait_port(port: int, timeout: float = 20.0) -> None:
    import socket

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"no router on port {port}")


def test_the_router_keeps_each_part_to_its_own_keys(tmp_path):
    """A secure run, attacked in the middle with the run's own credentials: agent 3 puts on
    agent 4's action key and on the world's summary, and poses as a world; the observer
    puts an action and poses as a world too; agent 3 listens to agent 4's view and the
    observers' keys. The router drops all of it: a subscriber with the world's credentials
    hears agent 3 on its own key alone, the world counts only that, nobody finds the forged
    world or configuration, and agent 3 hears nothing it may not."""
    port = free_port()
    out = tmp_path / "attacked"
    with launched("launch", "--secure", "--scenario", "swap", "--agents", "4", "--spacing", "6", "--port", str(port),
                  "--headless", "--out", out, cwd=tmp_path) as (proc, lines):  # ~5 s: time for the attack
        run_id = lines.wait_for(lambda m: m.get("type") == "metrics")["run_id"]
        secure = out / "secure"
        heard, summaries = [], []
        with _open(secure / "world.json5") as spy, _open(secure / "observer.json5") as watcher, \
                _open(secure / "agent-3.json5") as three, _open(secure / "observer.json5") as observer:
            spy.declare_subscriber(keys.action(run_id, "*"),
                                   lambda s: heard.append((str(s.key_expr), s.payload.to_bytes())))
            watcher.declare_subscriber(keys.world(run_id, "summary"),
                                       lambda s: summaries.append(s.payload.to_bytes()))
            snooped = []
            for key in (keys.view(run_id, 4), keys.world(run_id, "metrics"), keys.world(run_id, "states")):
                three.declare_subscriber(key, lambda s: snooped.append(str(s.key_expr)))
            forged = [three.liveliness().declare_token(keys.alive_world("forged")),
                      three.declare_queryable(keys.config("forged"), lambda q: q.reply(q.key_expr, FORGED)),
                      observer.liveliness().declare_token(keys.alive_world("forged-too")),
                      observer.declare_queryable(keys.config("forged"), lambda q: q.reply(q.key_expr, FORGED))]
            # The declarations reach the router: the spy's once it hears every real agent;
            # the denied ones give no sign, so they get a moment more.
            deadline = time.monotonic() + 60
            while len({k for k, _ in heard}) < 4 and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.5)
            for _ in range(5):
                three.put(keys.action(run_id, 4), FORGED)
                three.put(keys.world(run_id, "summary"), FORGED)
                three.put(keys.action(run_id, 3), b"own key")  # allowed; the world counts it invalid
                observer.put(keys.action(run_id, 2), FORGED)
            live = {keys.run_of(str(r.ok.key_expr)) for r in watcher.liveliness().get(keys.ALL_ALIVE_WORLDS,
                                                                                      timeout=1.0) if r.ok}
            configs = [r for r in watcher.get(keys.config("forged"), timeout=1.0)]
            time.sleep(0.3)
            for entity in forged:
                entity.undeclare()
        end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=60)
        assert proc.wait(timeout=10) == 0
    assert [p for _, p in heard if p == FORGED] == []
    assert [k for k, p in heard if p == b"own key"] == [keys.action(run_id, 3)] * 5
    assert len({k for k, _ in heard}) == 4  # the spy heard every real agent meanwhile
    assert FORGED not in summaries
    assert live == {run_id} and configs == []
    assert snooped == []  # agent 3 reads neither agent 4's view nor the observers' keys
    assert end["invalid_messages"] == 5  # agent 3's own-key garbage, nothing else
    assert end["collisions"] == 0 and end["arrived"] == 4
    assert not processes_with(str(out))


def test_a_secure_launch_runs_to_its_end_and_keeps_its_secrets(tmp_path):
    out = tmp_path / "secure-run"
    ran = run_swarm("launch", "--secure", "--scenario", "swap", "--agents", "3", "--headless", "--out", out,
                    cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "arrived" and summary["arrived"] == 3
    assert summary["collisions"] == 0 and summary["invalid_messages"] == 0
    secure = out / "secure"
    assert stat.S_IMODE(secure.stat().st_mode) == 0o700
    assert {stat.S_IMODE(p.stat().st_mode) for p in secure.iterdir()} == {0o600}
    passwords = [line.split(":", 1)[1] for line in (secure / "users.txt").read_text().splitlines()]
    assert len(passwords) == 6
    text = ran.stdout + ran.stderr + "".join(p.read_text() for p in (out / "logs").iterdir())
    assert not [p for p in passwords if p in text]
    assert not processes_with(str(out))


# Six vehicles on parallel lanes 2 m apart, 4 m each: however long a restart takes, a
# stopped vehicle is in nobody's way, so every agent arrives (in a flower the stopped vehicle
# in the middle could leave two agents circling each other until max_time, 1 run in 6).
LANES = "name = \"lanes\"\nmax_time = 60.0\n" + "".join(
    f"\n[[agents]]\nstart = [0.0, {2.0 * i}, 0.0]\ngoal = [4.0, {2.0 * i}]\n" for i in range(6))


def test_a_restarted_agent_of_a_secure_run_comes_back_with_its_credentials(tmp_path):
    out = tmp_path / "restarted"
    lanes = tmp_path / "lanes.toml"
    lanes.write_text(LANES)
    with launched("launch", "--secure", "--restart", "--scenario", lanes, "--headless",
                  "--out", out, cwd=tmp_path) as (proc, lines):
        lines.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= 20)
        (victim,) = processes_with(str(out / "secure" / "agent-2.json5"))
        os.kill(victim, signal.SIGKILL)
        end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=120)
        assert proc.wait(timeout=10) == 0
    assert "restart 1 of" in (out / "logs" / "agent-2.log").read_text()
    events = [(e["kind"], e["detail"]) for e in read_run_log(out / "trajectory.mcap").events
              if e["kind"] in ("agent_died", "agent_joined") and e["agents"] == [2]]
    assert [kind for kind, _ in events] == ["agent_died", "agent_joined"] and events[1][1] == "rejoined"
    assert end["arrived"] == 6 and end["collisions"] == 0
    assert not processes_with(str(out))


def test_the_shipped_router_configs_are_valid_zenoh_configs(tmp_path):
    import zenoh

    files = sorted((REPO / "deploy").glob("*.json5"))
    assert len(files) == 3
    for path in files:
        zenoh.Config.from_file(str(path))  # raises on a misspelt key or message kind
    port = free_port()
    conf = zenoh.Config.from_file(str(REPO / "deploy" / "router-one-host.json5"))
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    with zenoh.open(conf), zenoh_client(port):
        pass


# --- TLS ------------------------------------------------------------------------------

needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None,
                                   reason="openssl is not installed: deploy/make_certs.sh needs it")


def _make_certs(directory, agents: int, names: str = "DNS:localhost,IP:127.0.0.1") -> None:
    made = subprocess.run(["bash", str(MAKE_CERTS), str(directory), str(agents), names], capture_output=True,
                          text=True, timeout=60)
    assert made.returncode == 0, made.stderr


def _tls_credentials(tmp_path, agents: int, endpoint: str):
    certs, creds = tmp_path / "certs", tmp_path / "creds"
    _make_certs(certs, agents)
    ran = run_swarm("deploy", "credentials", "--agents", str(agents), "--out", creds, "--tls", certs,
                    "--listen", endpoint, cwd=tmp_path, timeout=30)
    assert ran.returncode == 0, ran.stderr
    return certs, creds


@needs_openssl
def test_a_run_over_mutual_tls_and_who_it_turns_away(tmp_path):
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    certs, creds = _tls_credentials(tmp_path, 3, endpoint)
    assert stat.S_IMODE((certs / "agent-0.key").stat().st_mode) == 0o600
    with launched("router", "--zenoh-config", creds / "router.json5", cwd=tmp_path) as (router, _):
        _wait_port(port)
        with launched("world", "--scenario", "swap", "--agents", "3", "--clock", "lockstep", "--run", "tls",
                      "--out", tmp_path / "run", "--zenoh-config", creds / "world.json5", "--headless",
                      cwd=tmp_path) as (world, lines), \
                launched("agent", "--ids", "0-2", "--zenoh-config", creds / "agent-{id}.json5",
                         cwd=tmp_path) as (agents, _):
            end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=60)
            assert world.wait(timeout=10) == 0 and agents.wait(timeout=10) == 0
        # Turned away: no client certificate, one from another CA, plain TCP on the port.
        observer = creds / "observer.json5"
        assert not _refused(observer)
        assert _refused(observer, transport__link__tls__connect_certificate=None,
                        transport__link__tls__connect_private_key=None)
        _make_certs(tmp_path / "other-ca", 0)
        assert _refused(observer, transport__link__tls__connect_certificate=str(tmp_path / "other-ca/observer.pem"),
                        transport__link__tls__connect_private_key=str(tmp_path / "other-ca/observer.key"))
        assert _refused(observer, connect__endpoints=[f"tcp/127.0.0.1:{port}"])
        router.send_signal(signal.SIGINT)
        assert router.wait(timeout=10) == 0
    assert end["run_id"] == "tls" and end["arrived"] == 3 and end["collisions"] == 0
    assert end["invalid_messages"] == 0


# --- three hosts: network namespaces --------------------------------------------------

@contextlib.contextmanager
def _hosts(count: int):
    """``count`` network namespaces as hosts, host 0 linked to each other host by a veth
    pair (host 0 at 10.231.<k>.1, host k at 10.231.<k>.2); deleted on leaving, with
    whatever runs in them. Skips the test where namespaces cannot be made."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2 (`ip netns`)")
    tag = f"sw{os.getpid() % 100000}"
    names = [f"{tag}h{k}" for k in range(count)]
    made: list[str] = []

    def ip(*args: str) -> None:
        done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
        if done.returncode != 0:
            raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")

    try:
        for name in names:
            try:
                ip("netns", "add", name)
            except RuntimeError as exc:
                pytest.skip(f"cannot make a network namespace: {exc}")
            made.append(name)
            ip("-n", name, "link", "set", "lo", "up")
        for k in range(1, count):
            hub_side, host_side = f"{tag}a{k}", f"{tag}b{k}"
            ip("link", "add", hub_side, "netns", names[0], "type", "veth", "peer", "name", host_side,
               "netns", names[k])
            for name, dev, address in ((names[0], hub_side, f"10.231.{k}.1/24"),
                                       (names[k], host_side, f"10.231.{k}.2/24")):
                ip("-n", name, "addr", "add", address, "dev", dev)
                ip("-n", name, "link", "set", dev, "up")
        yield names
    finally:
        for name in made:
            for pid in subprocess.run(["ip", "netns", "pids", name], capture_output=True, text=True,
                                      timeout=10).stdout.split():
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)


@contextlib.contextmanager
def _on_host(host: str, *args, cwd):
    """``swarm ARGS`` inside network namespace ``host``, with its stdout lines; killed and
    reaped on leaving."""
    proc = subprocess.Popen(["ip", "netns", "exec", host, *swarm_command(*args)], cwd=cwd, env=swarm_env(),
                            text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        yield proc, Lines(proc.stdout)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()


@contextlib.contextmanager
def _up(lines: Lines, timeout: float = 30.0):
    """Wait for a router's "swarm router: up" line (it listens from then on)."""
    deadline = time.monotonic() + timeout
    while True:
        line = lines.queue.get(timeout=max(deadline - time.monotonic(), 0.01))
        assert line is not None, "the router exited before it was up"
        if line.startswith("swarm router: up"):
            break
    yield


@needs_openssl
def test_three_hosts_over_mutual_tls_with_a_router_on_each_side(tmp_path):
    """Host 0 runs the main router, host 1 the world, host 2 the agents behind a router of
    its own meshed with host 0's (the scale-out path of deploy/README.md): every link is
    mutual TLS, every router enforces the access rules on its own clients."""
    agents = 4
    certs, creds = tmp_path / "certs", tmp_path / "creds"
    _make_certs(certs, agents, "IP:10.231.1.1,IP:10.231.2.1,IP:127.0.0.1,DNS:localhost")
    ran = run_swarm("deploy", "credentials", "--agents", str(agents), "--out", creds, "--tls", certs,
                    "--listen", "tls/0.0.0.0:7447", "--connect", "tls/10.231.1.1:7447", cwd=tmp_path, timeout=30)
    assert ran.returncode == 0, ran.stderr
    router = creds / "router.json5"
    with _hosts(3) as (hub, world_host, agents_host):
        with _on_host(hub, "router", "--zenoh-config", router, cwd=tmp_path) as (main_router, up), \
                _up(up), \
                _on_host(agents_host, "router", "--zenoh-config", router, "--listen", "tls/127.0.0.1:7447",
                         "--connect", "tls/10.231.2.1:7447", cwd=tmp_path) as (local_router, up_too), \
                _up(up_too):
            with _on_host(world_host, "world", "--scenario", "swap", "--agents", str(agents), "--clock", "lockstep",
                          "--run", "hosts", "--out", tmp_path / "run", "--zenoh-config", creds / "world.json5",
                          "--headless", "--join-timeout", "30", cwd=tmp_path) as (world, lines), \
                    _on_host(agents_host, "agent", "--ids", f"0-{agents - 1}", "--wait", "30", "--zenoh-config",
                             creds / "agent-{id}.json5", "--connect", "tls/127.0.0.1:7447",
                             cwd=tmp_path) as (host_agents, _):
                end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=60)
                assert world.wait(timeout=10) == 0, world.stderr.read()
                assert host_agents.wait(timeout=10) == 0, host_agents.stderr.read()
            assert main_router.poll() is None and local_router.poll() is None
    assert end["run_id"] == "hosts" and end["arrived"] == agents and end["collisions"] == 0
    assert end["invalid_messages"] == 0 and end["deadline_misses"] == 0
