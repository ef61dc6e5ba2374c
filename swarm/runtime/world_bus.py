"""The world's Zenoh declarations for one run, in one place (docs/protocol.md, "Keys"):
the config queryable, the agents' liveliness and action subscribers, a view publisher per
agent, the world's states, metrics, events and summary publishers, and its liveliness
token. :class:`WorldBus` declares them on open and undeclares them all on close.
"""

from __future__ import annotations

from typing import Any, Callable

from swarm.net import keys

TOPICS = ("states", "metrics", "events", "summary")


class WorldBus:
    """Run ``run_id``'s keys on ``session`` for ``n`` agents. ``lockstep``: views block on
    a congested link (lockstep waits for the answers, so a view must not be dropped); in
    realtime they are dropped (a stale view is worth less than the next). The callbacks
    run on Zenoh's threads: ``on_config(query)``, ``on_presence(sample)``, ``on_action(sample)``
    and, with diagnostics, ``on_why(sample)`` (the agents' decision records)."""

    def __init__(self, session: Any, run_id: str, n: int, lockstep: bool, *,
                 on_config: Callable[[Any], None], on_presence: Callable[[Any], None],
                 on_action: Callable[[Any], None], on_why: Callable[[Any], None] | None = None) -> None:
        self.session, self.run_id, self.n, self.lockstep = session, run_id, n, lockstep
        self._callbacks = (on_config, on_presence, on_action)
        self._on_why = on_why
        self.views: list[Any] = []
        self._topics: dict[str, Any] = {}
        self._declared: list[Any] = []
        self._token: Any = None

    def __enter__(self) -> WorldBus:
        from zenoh import CongestionControl

        s, run = self.session, self.run_id
        on_config, on_presence, on_action = self._callbacks
        self._declared = [
            s.declare_queryable(keys.config(run), on_config),
            s.liveliness().declare_subscriber(keys.alive_agent(run, "*"), on_presence, history=True),
            s.declare_subscriber(keys.action(run, "*"), on_action),
        ]
        if self._on_why is not None:
            self._declared.append(s.declare_subscriber(keys.why(run, "*"), self._on_why))
        congestion = CongestionControl.BLOCK if self.lockstep else CongestionControl.DROP
        self.views = [s.declare_publisher(keys.view(run, i), congestion_control=congestion)
                      for i in range(self.n)]
        self._topics = {topic: s.declare_publisher(keys.world(run, topic)) for topic in TOPICS}
        self._token = s.liveliness().declare_token(keys.alive_world(run))
        return self

    def put(self, topic: str, payload: bytes) -> None:
        """Publish on ``swarm/<run>/world/<topic>``."""
        self._topics[topic].put(payload)

    def __exit__(self, *exc_info: object) -> None:
        """Undeclare everything (the session may be gone already: what fails is let be)."""
        for entity in [self._token, *self._declared, *self.views, *self._topics.values()]:
            try:
                if entity is not None:
                    entity.undeclare()
            except Exception:
                pass
