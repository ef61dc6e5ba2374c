"""Running independent jobs of a script (the evaluation table, the density sweep) in
``jobs`` worker processes started with ``spawn``, or in this process when ``jobs`` is 1."""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from typing import Any, Callable, Hashable, Sequence


def run_jobs(fn: Callable[..., Any], tasks: Sequence[tuple[Hashable, tuple]], jobs: int,
             done: Callable[[Hashable, Any], None]) -> None:
    """``fn(*args)`` for every ``(key, args)`` of ``tasks``, ``jobs`` at a time, in the given
    order; ``done(key, result)`` in this process as each one finishes. An error in a job
    cancels those not yet started and is raised here."""
    if jobs == 1:
        for key, args in tasks:
            done(key, fn(*args))
        return
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
        pending = {pool.submit(fn, *args): key for key, args in tasks}
        try:
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    done(pending.pop(future), future.result())
        except BaseException:
            for future in pending:
                future.cancel()
            raise
