"""Which Zenoh session is the world's: the check that a message ending or changing a run
comes from the world itself (docs/protocol.md, section 2, "Who speaks for the world").

Without ``--secure`` any client of the router may publish on any key, and Zenoh gives a
subscriber nothing to tell who published a sample (``sample.source_info`` is empty unless
the sender fills it in, and then it says what the sender wants). Two things are reliable:

* a query's replies carry the replier's session id (``reply.replier_id.zid``), and a router
  refuses a second session with a zid that is already connected;
* a liveliness subscriber hears a token's DELETE only when the last token on its key is
  gone, so a second token on the world's key can neither fake its arrival twice nor its
  departure while the world's own token stands.

So the world writes its own session id into the configuration it answers with
(``world_session``), and a configuration is the world's when that field equals the
replier's id. An agent takes its configuration only from such a reply, and only when one
session answers so; it takes a summary for the end of the run only once no session answers
the run's configuration as its world any more (the world withdraws its queryable right
after it publishes the summary). A summary while the world still answers is not the end.
"""

from __future__ import annotations

from typing import Any

from swarm.net import keys
from swarm.net.messages import MAX_CONFIG_BYTES, InvalidMessage, _unpack


class Impostor(Exception):
    """More than one session answers as the world of a run: the text names them."""


def replies(session: Any, run_id: str, timeout: float = 1.0) -> list[tuple[str | None, bytes]]:
    """Every reply to a get on the run's config key, unconsolidated (Zenoh's default keeps
    one reply per key, the last, so an impostor's would hide the world's): (the replier's
    session id, or None if the reply carries none, and the payload)."""
    from zenoh import ConsolidationMode

    out = []
    for reply in session.get(keys.config(run_id), timeout=timeout, consolidation=ConsolidationMode.NONE):
        if reply.ok is None:
            continue
        replier = reply.replier_id
        out.append((None if replier is None else str(replier.zid), reply.ok.payload.to_bytes()))
    return out


def world_replies(found: list[tuple[str | None, bytes]], run_id: str) -> dict[str, bytes]:
    """Of ``found`` (:func:`replies`), the configurations of ``run_id`` that their own
    world sent: payload's ``world_session`` equal to the replier's id. By session id."""
    worlds: dict[str, bytes] = {}
    for replier, payload in found:
        if replier is None:
            continue
        try:
            message = _unpack(payload, MAX_CONFIG_BYTES)
        except InvalidMessage:
            continue
        if message.get("run_id") == run_id and message.get("world_session") == replier:
            worlds.setdefault(replier, payload)
    return worlds


def the_world(found: list[tuple[str | None, bytes]], run_id: str) -> tuple[str, bytes] | None:
    """The one world's (session id, configuration) among ``found``; None when no reply is a
    world's own; :class:`Impostor` when several sessions answer as the world."""
    worlds = world_replies(found, run_id)
    if len(worlds) > 1:
        raise Impostor(f"{len(worlds)} sessions answer as the world of run {run_id} "
                       f"({', '.join(sorted(worlds))}); without --secure nothing tells the world "
                       "from an impostor: stop the other one, or run with --secure")
    if not worlds:
        return None
    return next(iter(worlds.items()))


def world_answers(session: Any, run_id: str, timeout: float = 1.0) -> bool:
    """Whether some session still answers the run's configuration as its world."""
    return bool(world_replies(replies(session, run_id, timeout), run_id))


END_CHECK_PERIOD = 0.2  # [s] after a summary, how often to ask whether the world has gone
END_GRACE = 5.0  # [s] a summary the world outlives this long was not the world's


class EndWatch:
    """The end of run ``run_id`` as an agent or a watcher believes it: a summary of the run
    has come (:meth:`summary_came`) and since then the world has gone (no session answers
    the run's configuration as its world), asked at most every :data:`END_CHECK_PERIOD`.
    A summary the world outlives by :data:`END_GRACE` was not the world's (:meth:`check`
    says "forged" once and forgets it). ``world_answers`` is injected for tests."""

    def __init__(self, session: Any, run_id: str, clock: Any, world_answers: Any = world_answers) -> None:
        self.session, self.run_id, self.clock = session, run_id, clock
        self._world_answers = world_answers
        self.pending: Any = None  #: the summary waiting for the world to go
        self._came = self._checked = 0.0

    def summary_came(self, summary: Any, replace: bool = False) -> bool:
        """Take a decoded summary of the run; False if one is waiting already (``replace``:
        then the newer one is kept instead, the wait goes on as before)."""
        if self.pending is not None:
            if replace:
                self.pending = summary
            return False
        self.pending, self._came, self._checked = summary, self.clock(), -float("inf")
        return True

    def check(self) -> str | None:
        """None (no summary waits, or not time to ask yet), "ended", "waiting" or "forged"."""
        if self.pending is None:
            return None
        now = self.clock()
        if now - self._checked < END_CHECK_PERIOD:
            return "waiting"
        self._checked = now
        if not self._world_answers(self.session, self.run_id):
            return "ended"
        if now - self._came > END_GRACE:
            self.pending = None
            return "forged"
        return "waiting"
