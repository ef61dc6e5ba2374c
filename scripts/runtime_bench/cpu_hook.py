"""Installed as ``sitecustomize`` by ``scripts/profile_agent.py --cpu`` (never imported by
the project): in every agent process it wraps the parts of the main loop's work with
``time.thread_time_ns`` (the main thread's own CPU time, so time spent waiting for a core
does not count, unlike a wall-clock sampler on a loaded machine) and writes, when the
agent's run ends, each part's CPU time per call as JSON to ``$AGENT_CPU_PARTS/<pid>.json``,
with the cyclic garbage collector's passes (``gc.callbacks``) among them.
Each wrapper costs one ``thread_time_ns`` pair (1 to 2 us): the parts include it."""

import gc
import importlib.abc
import importlib.util
import json
import os
import sys
import time

OUT = os.environ.get("AGENT_CPU_PARTS")
PARTS: dict[str, list[int]] = {}
_clock = time.thread_time_ns


def _timed(function, part):
    def timed(*args, **kwargs):
        started = _clock()
        try:
            return function(*args, **kwargs)
        finally:
            PARTS.setdefault(part, []).append(_clock() - started)
    return timed


def _install(agent_module) -> None:
    from rlorca.recovery import OneRecovery

    Agent = agent_module.Agent
    answer, timed_puts = Agent.answer, {}

    def answer_timing_its_put(self, payloads, put):  # Zenoh's put (or the fault injection's send)
        timed = timed_puts.get(put)
        if timed is None:
            timed = timed_puts[put] = _timed(put, "put the action")
        return answer(self, payloads, timed)

    Agent.answer = answer_timing_its_put
    for owner, name, part in ((agent_module, "_take", "take the samples"), (Agent, "_stop_why", "the loop's checks"),
                              (Agent, "_run_ended", "run ended?"),
                              (agent_module, "unpack_view", "decode the view"),
                              (OneRecovery, "update_one", "recovery"), (Agent, "_predict", "planning the lead"),
                              (Agent, "_report", "diagnostics record"), (agent_module, "pack_action", "pack the action"),
                              (Agent, "_brake", "brake"),
                              (Agent, "answer", "answer()"), (agent_module, "binding_count", "summary record"),
                              (OneRecovery, "policy_goal", "policy goal"), (Agent, "_detour", "detour")):
        setattr(owner, name, _timed(getattr(owner, name), part))
    init, run = Agent.__init__, Agent.run

    def __init__(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self._decide = _timed(self._decide, "decide")
        one_agent = self._one_agent  # the compiled decision the agent calls itself: its calls timed alike

        def timed_one_agent(*args):
            one = one_agent(*args)
            return None if one is None else _TimedOneAgent(one)

        self._one_agent = timed_one_agent
        self._nudge = _timed(self._nudge, "nudge")
        self.parent_gone = _timed(self.parent_gone, "launcher gone?")

    def run_and_write(self):
        try:
            return run(self)
        finally:
            with open(os.path.join(OUT, f"{os.getpid()}.json"), "w") as fh:
                json.dump({"agent": self.id, "echo": self.echo, "parts": PARTS}, fh)

    Agent.__init__, Agent.run = __init__, run_and_write
    started = []

    def on_gc(phase, info):  # the cyclic collector's passes, by generation
        if phase == "start":
            started.append(_clock())
        elif started:
            PARTS.setdefault(f"gc, generation {info['generation']}", []).append(_clock() - started.pop())

    gc.callbacks.append(on_gc)


class _TimedOneAgent:
    """rlorca.decision.one_agent's object with its two methods timed: decide, and the summary
    record's binding count."""

    def __init__(self, one) -> None:
        self.decide = _timed(one.decide, "decide")
        self.binding = _timed(one.binding, "summary record")


class _Finder(importlib.abc.MetaPathFinder):
    """Wraps swarm.runtime.agent as soon as it is imported."""

    def find_spec(self, name, path, target=None):
        if name != "swarm.runtime.agent":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        execute = spec.loader.exec_module

        def exec_module(module):
            execute(module)
            _install(module)

        spec.loader.exec_module = exec_module
        return spec


if OUT:
    sys.meta_path.insert(0, _Finder())
