"""The world's action bookkeeping: which action of which agent is applied at which tick.

:class:`ActionBook` checks every action that comes in (:func:`swarm.net.messages.unpack_action`),
keeps each agent's valid actions by the tick they are meant for (``view tick + lead``) and,
at each tick, chooses what every vehicle does: the action meant for the tick, a held one
(a deadline miss, at most ``hold_ticks`` old), a park (an agent that has arrived), or a
brake. It counts what the summary reports of it. No Zenoh, no clock: tested on its own
(tests/test_world_actions.py).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
from rlorca.safety import Status

from swarm.net import keys
from swarm.net.messages import MAX_LEAD, InvalidLog, InvalidMessage, unpack_action

COMPUTE_SAMPLES = 100_000  # decision times kept for the percentiles; the older half goes
LEAD_MEMORY = 20  # [actions] an agent's recent leads, which size its views' reach
REACH_SLACK = 2  # [ticks] a view's reach over the largest recent lead of its agent


class ActionBook:
    """The actions of ``n`` agents of the robots ``bike`` (a model, or a
    :class:`rlorca.dynamics.fleet.Fleet` of one per agent: each agent's action box bounds
    its actions); ``invalid`` logs and counts what is rejected."""

    def __init__(self, n: int, hold_ticks: int, bike: Any, invalid: InvalidLog) -> None:
        from rlorca.dynamics.fleet import Fleet

        self.n, self.hold_ticks, self.invalid = n, hold_ticks, invalid
        self.fleet = Fleet.of(bike, n)
        self.bounds = [tuple(float(b) for b in m.action_scale) for m in self.fleet.models]  #: per agent
        # Each agent's valid actions by the tick they are meant for (view tick + lead), the
        # newest view's for each; those before the tick applied last are forgotten.
        self.pending: list[dict[int, Any]] = [{} for _ in range(n)]
        self.braking = np.zeros(n, dtype=bool)  #: braking at the world's hand at the last tick
        self.newly_braking: np.ndarray = np.zeros(0, dtype=np.int64)  #: live ones that began to
        self.deadline_misses = 0  #: per live agent and tick: stepped without its action
        self.late_actions = 0  #: valid actions that arrived after their tick was stepped
        self.lead_counts = np.zeros(MAX_LEAD + 1, dtype=np.int64)  #: valid actions by their lead
        self.held = np.zeros(n, dtype=bool)  #: at the last tick: applied an action meant for an earlier one
        self.held_braked = 0  #: held actions the stopping guard's rule refused (braked instead)
        self.agent_rejected = np.zeros(n, dtype=np.int64)  #: views the agents say they rejected
        self.agent_dropped = np.zeros(n, dtype=np.int64)  #: actions the agents' own faults dropped
        self.compute_us: list[float] = []  #: [us] the agents' decision times
        # each agent's last LEAD_MEMORY leads (a ring; before any action: the most there is)
        self._leads = np.full((n, LEAD_MEMORY), MAX_LEAD, dtype=np.int64)
        self._lead_at = np.zeros(n, dtype=np.int64)
        self.reach_sent: dict[int, np.ndarray] = {}  #: view tick -> (N,) the reach its views had
        #: valid actions planned further ahead than their view's reach (decided on a view that
        #: may have left out someone the longer roll-forward would bring among the K nearest)
        self.beyond_reach = 0
        #: gets ``(key, action)`` for every valid action carrying a decision's summary record
        self.on_summary: Callable[[str, Any], None] | None = None

    def answered(self, tick: int) -> np.ndarray:
        """(N,) bool: who has an action meant for ``tick`` already."""
        return np.array([tick in pending for pending in self.pending])

    def accept(self, key: str, payload: bytes, tick: int) -> int | None:
        """Check one action received on ``key`` while the world is at ``tick`` (-1: before
        the first view); keep it unless the agent has sent one from a newer view for the same
        tick. Returns the agent's id when it now has an action meant for ``tick``."""
        try:
            who = keys.agent_of(key)
            bounds = self.bounds[who] if who is not None and 0 <= who < self.n else self.bounds[0]
            action = unpack_action(payload, who, self.n, max(tick, 0), bounds)
            if tick < 0:
                raise InvalidMessage("an action before the world published any view")
        except InvalidMessage as exc:
            self.invalid.reject(keys.sender_of(key, self.n), str(exc))
            return None
        i = action.id
        if action.summary is not None and self.on_summary is not None:
            self.on_summary(key, action)
        self.agent_rejected[i] = max(self.agent_rejected[i], action.rejected)
        self.agent_dropped[i] = max(self.agent_dropped[i], action.dropped)
        self.compute_us.append(action.compute_us)
        if len(self.compute_us) > COMPUTE_SAMPLES:
            del self.compute_us[: len(self.compute_us) // 2]
        self.lead_counts[action.lead] += 1
        self._leads[i, self._lead_at[i] % LEAD_MEMORY] = action.lead
        self._lead_at[i] += 1
        reach = self.reach_sent.get(action.tick)
        if reach is not None and action.lead > reach[i]:
            self.beyond_reach += 1
        target = action.tick + action.lead
        if target < tick:
            self.late_actions += 1
            if target < tick - self.hold_ticks:
                return None  # too old even to hold
        pending = self.pending[i]
        known = pending.get(target)
        if known is None or action.tick >= known.tick:
            pending[target] = action
        return i if target == tick else None

    def reach(self, most: int) -> np.ndarray:
        """``(N,)`` [ticks] how far each agent's next view must hold everyone for: REACH_SLACK
        ticks beyond the largest lead of its last LEAD_MEMORY actions, at most ``most`` (the
        farthest an agent predicts); ``most`` until its actions have come."""
        return np.minimum(self._leads.max(axis=1) + REACH_SLACK, most)

    def sent_reach(self, tick: int, reach: np.ndarray) -> None:
        """Note the reach of the views of ``tick`` (the last 4 x LEAD_MEMORY ticks' are kept)."""
        self.reach_sent[tick] = reach
        self.reach_sent.pop(tick - 4 * LEAD_MEMORY, None)

    def actions_for(self, tick: int, answered: np.ndarray, alive: np.ndarray, arrived: np.ndarray,
                    states: np.ndarray, dt: float, park: Callable[[int], Any]):
        """The actions to apply at ``tick``: ``(actions, combined, status, backing)``.

        Each live agent's action meant for this tick (the view's tick plus the agent's
        prediction lead) or, failing that (a deadline miss), the one meant for the latest tick
        before, if at most ``hold_ticks`` before. A live agent that has ``arrived`` and whose
        answer is missing is parked by ``park(i)`` (a :class:`rlorca.decision.Decision`), as
        it would park itself, instead of repeating an older action that may still be driving
        on towards the goal. Everyone else brakes (``states``: the vehicles, to brake from).
        Actions meant for later ticks wait."""
        n = self.n
        actions, combined = np.zeros((n, 2)), np.zeros((n, 2))
        status, backing = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool)
        target = np.full(n, -(10**9), dtype=np.int64)
        for i, pending in enumerate(self.pending):
            due = [t for t in pending if t <= tick]
            if not due:
                continue
            target[i] = latest = max(due)
            a = pending[latest]
            actions[i], combined[i], status[i], backing[i] = a.action, a.combined, a.status, a.backing
            for t in due:
                if t < latest:
                    del pending[t]
        live_missing = ~answered & alive
        self.deadline_misses += int(live_missing.sum())
        apply = alive & (answered | (tick - target <= self.hold_ticks))
        parking = alive & ~answered & arrived
        self.held = apply & ~answered & ~parking  #: who gets an older action at this tick
        for i in np.flatnonzero(parking):
            d = park(int(i))
            actions[i], combined[i], status[i], backing[i] = d.action, d.action, int(d.status), False
        apply |= parking
        brake = ~apply
        if brake.any():
            actions[brake] = self.fleet.brake(states, dt)[brake]
            combined[brake] = actions[brake]
            status[brake], backing[brake] = int(Status.BRAKED), False
        self.newly_braking = np.flatnonzero(brake & ~self.braking & alive)
        self.braking = brake
        return actions, combined, status, backing

    def lead_figures(self) -> dict[str, int | None]:
        """The median and the largest lead of the valid actions (summary.json ``lead_ticks``)."""
        counts = self.lead_counts
        total = int(counts.sum())
        if total == 0:
            return {"p50": None, "max": None}
        cumulative = np.cumsum(counts)
        return {"p50": int(np.searchsorted(cumulative, (total + 1) / 2)),
                "max": int(np.flatnonzero(counts)[-1])}


def refused_holds(held: np.ndarray, actions: np.ndarray, states: np.ndarray, velocities: np.ndarray, fleet: Any,
                  params: Any, dt: float) -> np.ndarray:
    """The agents among ``held (N,)`` whose held physical action ``actions[i]`` the stopping
    guard's rule (:func:`rlorca.decision.stopping_path_blocked`, ``params`` a
    :class:`rlorca.decision.DecisionParams`) refuses on the world's own ``states`` and
    ``velocities``, against every other vehicle within ``sensing_range``: their ids, ascending.

    An agent's guard passed each action for its own tick only, on the promise that the agent
    can brake from the next one on; repeating the action at a tick the agent did not answer
    breaks that promise (an action at the rule's limit, or accelerating, taken twice). So a
    held action is applied only where the rule still passes it for this tick; elsewhere the
    vehicle brakes, as the rule's fallback is."""
    from rlorca.decision import stopping_path_blocked

    ids = np.flatnonzero(held)
    refused = np.zeros(len(ids), dtype=bool)
    if not len(ids):
        return ids.astype(np.int64)
    positions, radii = states[:, :2], fleet.radii
    d = positions[None, :, :] - positions[ids, None, :]  # (H, N, 2): every vehicle from each held one
    near = np.einsum("hnj,hnj->hn", d, d) <= params.sensing_range ** 2
    near[np.arange(len(ids)), ids] = False
    for model, members in fleet.groups:  # one call per robot model (up to the radius) among them
        rows = np.flatnonzero(np.isin(ids, members))
        if not len(rows):
            continue
        h = ids[rows]
        refused[rows] = stopping_path_blocked(
            states[h], actions[h], np.broadcast_to(positions, (len(h), *positions.shape)),
            np.broadcast_to(velocities, (len(h), *velocities.shape)), near[rows], radii[h],
            np.broadcast_to(radii, (len(h), len(radii))), model, dt, params.safety_margin)
    return ids[refused].astype(np.int64)
