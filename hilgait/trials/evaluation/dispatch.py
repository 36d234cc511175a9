"""Pull-based dispatch of a batch's slots to Ray workers: the one scheduler under the twin's Ray backend and a fleet of rigs.

A worker that is free takes a pending slot (no up-front assignment), so one
slow worker does not hold the batch; results come back in index order
whatever finished first. Which free worker takes which pending slot is the
caller's ``choose`` (the twin's backend: the first free worker, the first
pending slot; a fleet on simulated time: the rig whose simulated clock is
earliest, or nobody yet, to wait for a busy rig that could be earlier).
``collect`` turns a finished task into its result and says whether its worker
stays (a rig that stopped answering does not).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, TypeVar

R = TypeVar("R")

# (free workers in the order they became free, pending slots in index order, busy worker -> its slot) -> (worker, slot) or None: wait
Choose = Callable[[list[int], list[int], dict[int, int]], "tuple[int, int] | None"]


def first_free(free: list[int], pending: list[int], busy: dict[int, int]) -> tuple[int, int] | None:
    """The plain pull rule: the worker free longest takes the lowest pending slot."""
    return free[0], pending[0]


class NoWorkers(RuntimeError):
    """Every worker is gone with slots still to walk."""


def pull(
    n: int, workers: list[int], submit: Callable[[int, int], Any], collect: Callable[[int, int, Any], tuple[R, bool]], choose: Choose = first_free,
) -> Iterator[tuple[int, R]]:
    """Walk slots ``0..n-1`` on ``workers`` (ids): ``submit(worker, slot)`` starts a task (a Ray object ref), ``collect(worker,
    slot, ref)`` gives its result and whether the worker takes more; yields ``(slot, result)`` in index order, each as soon as
    it and every slot before it are done. Raises ``NoWorkers`` when slots remain and no worker is left."""
    import ray

    pending, free = list(range(n)), list(workers)
    running: dict[Any, tuple[int, int]] = {}  # object ref -> (worker, slot)
    done: dict[int, R] = {}
    for k in range(n):
        while k not in done:
            while free and pending:
                picked = choose(free, pending, {w: s for w, s in running.values()})
                if picked is None:
                    break
                w, slot = picked
                free.remove(w)
                pending.remove(slot)
                running[submit(w, slot)] = (w, slot)
            if k in done:
                break
            if not running:
                raise NoWorkers(f"slots {[s + 1 for s in pending]} have no worker left to walk them")
            ready, _ = ray.wait(list(running), num_returns=1)
            w, slot = running.pop(ready[0])
            done[slot], keep = collect(w, slot, ready[0])
            if keep:
                free.append(w)
        yield k, done.pop(k)
