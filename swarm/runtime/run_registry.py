"""Where the runs that ``swarm launch`` is running on this machine can be reached, so that
a plain ``swarm watch`` in another terminal finds the newest one.

``swarm launch`` listens on a free port; it writes ``<run dir>/endpoint.json`` (kept after
the run: where it was served) and the same record as ``<run id>.json`` in this user's
registry directory, :func:`registry_dir`, which it removes when it ends. A record whose
launcher process is gone (killed before it could clean up) counts as not there and is
removed by the next reader.

    {"run_id": "...", "endpoint": "tcp/127.0.0.1:40123", "run_dir": "/abs/path",
     "pid": 1234, "started": 1797000000.0, "zenoh_config": null}

``zenoh_config`` is the observer's json5 of a ``--secure`` run (null otherwise).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ENDPOINT_FILE = "endpoint.json"  # in the run directory
REGISTRY_ENV = "SWARM_RUNTIME_DIR"  # overrides where the registry lives (tests use it)


@dataclass(frozen=True)
class LiveRun:
    run_id: str
    endpoint: str  #: the router a client connects to
    run_dir: str
    pid: int  #: the launcher's process
    started: float  #: [s] Unix time
    zenoh_config: str | None = None  #: the observer's json5 of a secure run


def registry_dir() -> Path:
    """``$SWARM_RUNTIME_DIR``, else ``$XDG_RUNTIME_DIR/swarm``, else ``<tmp>/swarm-<uid>``."""
    if os.environ.get(REGISTRY_ENV):
        return Path(os.environ[REGISTRY_ENV])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "swarm"
    return Path(tempfile.gettempdir()) / f"swarm-{os.getuid()}"


def register(run_id: str, endpoint: str, run_dir: Path, zenoh_config: Path | None = None) -> Path | None:
    """Write the run's record into its run directory and the registry; the registry file
    (to :func:`unregister` at the end), or None if the registry cannot be written (the
    run goes on; ``swarm watch --connect`` still works)."""
    entry = LiveRun(run_id, endpoint, str(run_dir), os.getpid(), time.time(),
                    None if zenoh_config is None else str(zenoh_config))
    text = json.dumps(asdict(entry), indent=1) + "\n"
    (run_dir / ENDPOINT_FILE).write_text(text)
    try:
        directory = registry_dir()
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        path = directory / f"{run_id}.json"
        partial = path.with_suffix(".partial")
        partial.write_text(text)
        partial.replace(path)
        return path
    except OSError:
        return None


def unregister(path: Path | None) -> None:
    if path is not None:
        try:
            path.unlink()
        except OSError:
            pass


def registered() -> list[LiveRun]:
    """The registered runs whose launcher is still alive, the newest first."""
    try:
        paths = list(registry_dir().glob("*.json"))
    except OSError:
        return []
    found = []
    for path in paths:
        try:
            entry = LiveRun(**json.loads(path.read_text()))
        except (OSError, ValueError, TypeError):
            continue
        if _alive(entry.pid):
            found.append(entry)
        else:
            unregister(path)
    return sorted(found, key=lambda e: e.started, reverse=True)


def find(run_id: str | None = None) -> LiveRun | None:
    """The newest live run, or run ``run_id`` if it is registered; None if there is none."""
    for entry in registered():
        if run_id is None or entry.run_id == run_id:
            return entry
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, OverflowError):
        return isinstance(pid, int) and pid > 0
    return True
