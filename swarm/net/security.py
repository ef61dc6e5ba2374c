"""Credentials and access control for a run: who may connect, and what each part may do.

Zenoh does the enforcing (deploy/README.md): the router reads a usrpwd dictionary (one
``user:password`` a line), refuses any session whose credentials are not in it, and applies
its ``access_control`` section, default deny, to every message between itself and each
client. This module writes those files:

* ``users.txt``: the dictionary, a random password per part (:mod:`secrets`);
* ``router.json5``: the router, with the dictionary and the access rules, and the
  ``router`` user's own credentials (for connecting to other routers, which let it do
  everything: each router enforces the rules on its own clients);
* ``world.json5``, ``observer.json5``, ``agent-<i>.json5``: one client configuration per
  part, each with its credentials.

The rules name keys with ``swarm/*/...``, so one set of files serves any run id. What each
user may do (keys after ``swarm/<run>/``; "read" is subscribe, get and the liveliness
subscriber and get, with the deliveries that answer them):

* ``agent-<i>`` writes ``agents/<i>/action`` (and ``agents/<i>/why``, its decisions'
  diagnostics) and the token ``alive/agents/<i>``; reads
  ``agents/<i>/view``, ``world/summary``, ``config`` and ``alive/world``;
* ``world`` writes ``agents/*/view`` and ``world/*``, the token ``alive/world`` and the
  answers to ``config``; reads ``agents/*/action``, ``agents/*/why`` and ``alive/agents/*``;
* ``observer`` writes nothing; reads ``world/*``, ``config`` and ``alive/**``.

Everything else is denied: agent 3 putting on ``agents/4/action`` is dropped by the router
before any subscriber sees it. All functions but :func:`write_credentials` are pure.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROUTER, WORLD, OBSERVER = "router", "world", "observer"
AGENTS = "agents"  # the subject of every agent together (user names are agent-<i>)
DICTIONARY = "users.txt"
PASSWORD_BYTES = 24  # of randomness per password (32 url-safe characters)

# The nine message kinds of zenoh 1.x access control, by what they do.
_PUT = "put"
_SUBSCRIBE = "declare_subscriber"
_QUERY, _REPLY, _QUERYABLE = "query", "reply", "declare_queryable"
_TOKEN, _TOKEN_SUBSCRIBE, _TOKEN_QUERY = ("liveliness_token", "declare_liveliness_subscriber",
                                          "liveliness_query")
ALL_MESSAGES = (_PUT, "delete", _SUBSCRIBE, _QUERY, _REPLY, _QUERYABLE, _TOKEN, _TOKEN_SUBSCRIBE,
                _TOKEN_QUERY)


def agent_user(agent: int) -> str:
    return f"agent-{agent}"


def part_names(agents: int) -> list[str]:
    """Every user of a run of ``agents`` agents, the router first."""
    return [ROUTER, WORLD, OBSERVER, *(agent_user(i) for i in range(agents))]


@dataclass(frozen=True)
class Credential:
    user: str
    password: str

    def __repr__(self) -> str:  # keep passwords out of tracebacks and logs
        return f"Credential({self.user!r}, password=...)"


def make_credentials(agents: int, token: Callable[[int], str] = secrets.token_urlsafe
                     ) -> dict[str, Credential]:
    """A fresh random password for every part of a run of ``agents`` agents."""
    if agents < 1:
        raise ValueError(f"agents must be 1 or more, got {agents}")
    return {name: Credential(name, token(PASSWORD_BYTES)) for name in part_names(agents)}


def dictionary_text(credentials: Iterable[Credential]) -> str:
    """The usrpwd dictionary: one ``user:password`` a line."""
    lines = []
    for c in credentials:
        if ":" in c.user or "\n" in c.user + c.password:
            raise ValueError(f"user {c.user!r}: ':' and newlines cannot be in a dictionary entry")
        lines.append(f"{c.user}:{c.password}\n")
    return "".join(lines)


# --- access control -------------------------------------------------------------------

def _rule(rule_id: str, flow: str, messages: Sequence[str], key_exprs: Sequence[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": list(messages),
            "key_exprs": list(key_exprs)}


def _writes(rule_id: str, key_exprs: Sequence[str]) -> list[dict[str, Any]]:
    """The rules that let a client publish on ``key_exprs``: its puts going in, and the
    subscriber declarations that tell its publishers someone listens coming out (without
    them a publisher sends nothing)."""
    return [_rule(f"{rule_id} publish", "ingress", [_PUT], key_exprs),
            _rule(f"{rule_id} listeners", "egress", [_SUBSCRIBE], key_exprs)]


def _reads(rule_id: str, subscribe: Sequence[str] = (), query: Sequence[str] = (),
           liveliness: Sequence[str] = ()) -> list[dict[str, Any]]:
    """The rules that let a client read: its declarations and queries going in (ingress),
    the samples, replies and tokens that answer them coming out (egress)."""
    rules = []
    if subscribe:
        rules += [_rule(f"{rule_id} subscribe", "ingress", [_SUBSCRIBE], subscribe),
                  _rule(f"{rule_id} receive", "egress", [_PUT], subscribe)]
    if query:
        rules += [_rule(f"{rule_id} query", "ingress", [_QUERY], query),
                  _rule(f"{rule_id} replies", "egress", [_REPLY], query)]
    if liveliness:
        rules += [_rule(f"{rule_id} follow", "ingress", [_TOKEN_SUBSCRIBE, _TOKEN_QUERY], liveliness),
                  _rule(f"{rule_id} tokens", "egress", [_TOKEN], liveliness)]
    return rules


def agent_rules(agent: int) -> list[dict[str, Any]]:
    """What agent ``agent`` alone may do (with :func:`every_agent_rules`)."""
    me = agent_user(agent)
    return [
        _rule(f"{me} publish", "ingress", [_PUT], [f"swarm/*/agents/{agent}/action",
                                                   f"swarm/*/agents/{agent}/why"]),
        _rule(f"{me} alive", "ingress", [_TOKEN], [f"swarm/*/alive/agents/{agent}"]),
        *_reads(me, subscribe=[f"swarm/*/agents/{agent}/view"]),
    ]


def every_agent_rules() -> list[dict[str, Any]]:
    """What every agent may do: learn that the world listens to the actions (it subscribes
    to all agents' at once; an agent still puts on its own key alone), and read the
    summary, the configuration and the world's presence."""
    return [
        _rule(f"{AGENTS} listeners", "egress", [_SUBSCRIBE], ["swarm/*/agents/*/action",
                                                               "swarm/*/agents/*/why"]),
        *_reads(AGENTS, subscribe=["swarm/*/world/summary"], query=["swarm/*/config"],
                liveliness=["swarm/*/alive/world"]),
    ]


def world_rules() -> list[dict[str, Any]]:
    return [
        *_writes("world", ["swarm/*/agents/*/view", "swarm/*/world/*"]),
        _rule("world alive", "ingress", [_TOKEN], ["swarm/*/alive/world"]),
        # It answers the configuration queries: declares the queryable, is handed the
        # queries, sends the replies.
        _rule("world serve", "ingress", [_QUERYABLE, _REPLY], ["swarm/*/config"]),
        _rule("world queries", "egress", [_QUERY], ["swarm/*/config"]),
        *_reads("world", subscribe=["swarm/*/agents/*/action", "swarm/*/agents/*/why"],
                liveliness=["swarm/*/alive/agents/*"]),
    ]


def observer_rules() -> list[dict[str, Any]]:
    return _reads("observer", subscribe=["swarm/*/world/*"], query=["swarm/*/config"],
                  liveliness=["swarm/*/alive/**"])


def router_rules() -> list[dict[str, Any]]:
    """Other routers (meshed across hosts) pass everything of swarm's both ways."""
    return [_rule(f"router {flow}", flow, ALL_MESSAGES, ["swarm/**"]) for flow in ("ingress", "egress")]


def access_control(agents: int, *, tls: bool = False) -> dict[str, Any]:
    """The router's ``access_control`` section for a run of ``agents`` agents: default
    deny; a subject per user and one for all agents, each allowed only its rules (a session
    gets the rules of every subject it matches).

    Parts are known by their usrpwd user name. So are other routers on the links they
    open to this one; but on a link this router opens, the other end has shown no password
    (usrpwd proves the opener alone), so with ``tls`` routers are known by their
    certificate's common name instead, ``router``, which only the CA can issue: a meshed
    deployment with access control needs TLS (deploy/README.md)."""
    users = [agent_user(i) for i in range(agents)]
    policies = [  # (subject, its rules)
        ({"id": ROUTER, "cert_common_names": [ROUTER]} if tls else {"id": ROUTER, "usernames": [ROUTER]},
         router_rules()),
        ({"id": WORLD, "usernames": [WORLD]}, world_rules()),
        ({"id": OBSERVER, "usernames": [OBSERVER]}, observer_rules()),
        ({"id": AGENTS, "usernames": users}, every_agent_rules()),
        *(({"id": user, "usernames": [user]}, agent_rules(i)) for i, user in enumerate(users)),
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [rule for _, rules in policies for rule in rules],
        "subjects": [subject for subject, _ in policies],
        "policies": [{"id": subject["id"], "rules": [r["id"] for r in rules], "subjects": [subject["id"]]}
                     for subject, rules in policies],
    }


# --- configurations -------------------------------------------------------------------

@dataclass(frozen=True)
class TlsFiles:
    """A part's certificate and key (PEM) and the CA that signed every part's certificate,
    as deploy/make_certs.sh writes them. With these the link is TLS and mutual: the router
    accepts only clients whose certificate the CA signed."""

    ca: Path
    certificate: Path
    private_key: Path

    @classmethod
    def in_directory(cls, directory: Path, part: str) -> TlsFiles:
        directory = Path(directory).resolve()
        return cls(directory / "ca.pem", directory / f"{part}.pem", directory / f"{part}.key")

    def missing(self) -> list[Path]:
        return [p for p in (self.ca, self.certificate, self.private_key) if not p.is_file()]


def _tls_section(tls: TlsFiles, *, listen: bool) -> dict[str, Any]:
    section = {"root_ca_certificate": str(tls.ca), "enable_mtls": True,
               "connect_certificate": str(tls.certificate), "connect_private_key": str(tls.private_key),
               "verify_name_on_connect": True}
    if listen:
        section.update(listen_certificate=str(tls.certificate), listen_private_key=str(tls.private_key))
    return section


def router_config(credential: Credential, dictionary_file: Path, agents: int,
                  listen: Sequence[str], connect: Sequence[str] = (), tls: TlsFiles | None = None
                  ) -> dict[str, Any]:
    """A router that admits only the users of ``dictionary_file`` and applies
    :func:`access_control`; ``credential`` is its own, to join other routers (``connect``)."""
    config: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": credential.user, "password": credential.password,
                                          "dictionary_file": str(dictionary_file)}},
                      "shared_memory": {"enabled": False}},  # as swarm's defaults (swarm.net.config)
        "access_control": access_control(agents, tls=tls is not None),
    }
    if tls is not None:
        config["transport"]["link"] = {"tls": _tls_section(tls, listen=True)}
    return config


def client_config(credential: Credential, connect: Sequence[str], tls: TlsFiles | None = None
                  ) -> dict[str, Any]:
    """A client that connects to ``connect`` as ``credential.user``."""
    config: dict[str, Any] = {
        "mode": "client",
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": credential.user, "password": credential.password}},
                      "shared_memory": {"enabled": False}},
    }
    if tls is not None:
        config["transport"]["link"] = {"tls": _tls_section(tls, listen=False)}
    return config


def json5_text(config: dict[str, Any], comment: str) -> str:
    """``config`` as a json5 file (JSON is json5) headed by ``comment``: sections indented,
    lists on one line, each rule, subject and policy on a line of its own."""
    head = "".join(f"// {line}\n".replace("// \n", "//\n") for line in comment.splitlines())
    return head + _layout(config, "") + "\n"


def _layout(value: Any, indent: str) -> str:
    inner = indent + "  "
    if isinstance(value, dict) and value:
        items = [f"{inner}{json.dumps(k)}: {_layout(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{indent}}}"
    if isinstance(value, list) and value and isinstance(value[0], dict):
        return "[\n" + ",\n".join(inner + json.dumps(v) for v in value) + f"\n{indent}]"
    return json.dumps(value)


# --- files ----------------------------------------------------------------------------

@dataclass(frozen=True)
class SecureFiles:
    """The files of :func:`write_credentials`; ``directory`` None means no security (every
    part on swarm's plain defaults), so callers need no special case."""

    directory: Path | None

    def config(self, part: str) -> Path | None:
        """The json5 of ``part`` (``router``, ``world``, ``observer``, ``agent-<i>``)."""
        return None if self.directory is None else self.directory / f"{part}.json5"

    def argv(self, part: str) -> list[str]:
        """The flags that give ``part`` its configuration (none without security)."""
        path = self.config(part)
        return [] if path is None else ["--zenoh-config", str(path)]

    @property
    def dictionary(self) -> Path | None:
        return None if self.directory is None else self.directory / DICTIONARY


INSECURE = SecureFiles(None)


def _write_secret(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` readable by its owner alone (0600 from the start)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)  # in case the file existed with wider permissions


def write_credentials(directory: Path, agents: int, *, listen: Sequence[str], connect: Sequence[str],
                      router_connect: Sequence[str] = (), tls_dir: Path | None = None,
                      credentials: dict[str, Credential] | None = None) -> SecureFiles:
    """Write the dictionary, the router's and every part's json5 into ``directory``
    (created 0700; every file 0600: they hold passwords). ``listen``: the router's
    endpoints; ``connect``: where the clients find it; ``router_connect``: other routers
    to join; ``tls_dir``: certificates from deploy/make_certs.sh (``ca.pem``,
    ``<part>.pem``, ``<part>.key``), for tls/ endpoints with mutual authentication."""
    credentials = credentials or make_credentials(agents)
    directory = Path(directory).resolve()
    directory.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(directory, 0o700)
    files = SecureFiles(directory)

    def tls(part: str) -> TlsFiles | None:
        return None if tls_dir is None else TlsFiles.in_directory(tls_dir, part)

    _write_secret(files.dictionary, dictionary_text(credentials.values()))
    header = "swarm: written by `swarm deploy credentials`; holds a password, keep it 0600.\n"
    router = router_config(credentials[ROUTER], files.dictionary, agents, listen, router_connect,
                           tls(ROUTER))
    _write_secret(files.config(ROUTER), json5_text(router, header + (
        "The router: admits the users of users.txt only, and lets each do only what its\n"
        "policy in access_control allows (default deny). On another host, keep this file\n"
        "and set the endpoints with `swarm router --zenoh-config router.json5 --listen EP\n"
        "--connect EP-OF-ANOTHER-ROUTER`.")))
    for part in part_names(agents)[1:]:
        what = {WORLD: "the world", OBSERVER: "an observer (swarm watch, the launcher's dashboard)"}.get(
            part, f"agent {part.removeprefix('agent-')}")
        _write_secret(files.config(part), json5_text(
            client_config(credentials[part], connect, tls(part)),
            header + f"The Zenoh client configuration of {what}."))
    return files


def secure_setup(run_dir: Path, agents: int, endpoint: str) -> SecureFiles:
    """Fresh credentials for one ``swarm launch --secure`` run in ``<run_dir>/secure/``:
    the router listens on ``endpoint``, every part connects to it."""
    return write_credentials(Path(run_dir) / "secure", agents, listen=[endpoint], connect=[endpoint])
