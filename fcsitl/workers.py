"""Worker processes that take the most important ready task first (``fcsitl reproduce``'s pool).

A :class:`concurrent.futures.ProcessPoolExecutor` runs tasks in the order they were submitted.
``fcsitl reproduce`` submits tasks as their inputs become ready (a controller's figures once its
analysis is in, a pair's coupled analysis once both axes are designed), so in submission order a
short task on the critical path could wait behind many figures. :class:`PriorityPool` keeps at
most one task per worker in the executor and holds the others in a heap: whenever a worker is
free, the ready task of the highest priority (then the earliest submitted) starts. Dispatching
happens in the calling thread, inside :meth:`PriorityPool.wait`; nothing runs in callbacks.

With ``workers <= 1`` every task runs at once in this process, in submission order (the same
task graph, no processes: what ``--jobs 1`` means).
"""

from __future__ import annotations

import concurrent.futures as cf
import heapq
import itertools
from collections.abc import Callable, Iterable
from typing import Any


class PriorityPool:
    """``workers`` forked worker processes fed by priority (see the module docstring).

    Parameters
    ----------
    workers : int
        Worker processes; ``<= 1``: run each task at once in this process.

    Use as a context manager (the workers are shut down on exit, queued tasks cancelled when
    leaving on an exception).
    """

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))
        self._executor: cf.ProcessPoolExecutor | None = None
        if self.workers > 1:
            import multiprocessing as mp

            ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
            self._executor = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
        self._ready: list = []  # heap of (-priority, sequence, fn, args, future)
        self._running: dict[cf.Future, cf.Future] = {}  # executor's future -> ours
        self._seq = itertools.count()

    def submit(self, priority: float, fn: Callable[..., Any], *args: Any) -> cf.Future:
        """Queue ``fn(*args)`` (a picklable module-level function); its future.

        Higher ``priority`` starts first among the ready tasks; ties in submission order.
        """
        fut: cf.Future = cf.Future()
        if self._executor is None:
            try:
                fut.set_result(fn(*args))
            except Exception as e:  # delivered by fut.result(), as a worker's exception is
                fut.set_exception(e)
            return fut
        heapq.heappush(self._ready, (-float(priority), next(self._seq), fn, args, fut))
        return fut  # started by the next wait() (so that a batch of submits starts by priority)

    def _fill(self) -> None:
        if self._executor is None:  # inline: nothing is ever queued
            return
        while self._ready and len(self._running) < self.workers:
            _, _, fn, args, fut = heapq.heappop(self._ready)
            self._running[self._executor.submit(fn, *args)] = fut

    def _step(self) -> None:
        """Wait until at least one running task finishes; hand its result over; start more."""
        done, _ = cf.wait(list(self._running), return_when=cf.FIRST_COMPLETED)
        for ef in done:
            fut = self._running.pop(ef)
            exc = ef.exception()
            if exc is not None:
                fut.set_exception(exc)
            else:
                fut.set_result(ef.result())
        self._fill()

    def wait(self, futures: Iterable[cf.Future], *, every: bool = False) -> set[cf.Future]:
        """Dispatch until one of ``futures`` is done (``every``: all of them); the done ones."""
        futures = list(futures)
        self._fill()
        while True:
            done = {f for f in futures if f.done()}
            if (len(done) == len(futures)) if every else (done or not futures):
                return done
            if not self._running:  # nothing queued or running can finish one of them
                raise RuntimeError("PriorityPool.wait: a future that this pool does not run")
            self._step()

    def shutdown(self, cancel: bool = False) -> None:
        """Stop the workers (after the running tasks); ``cancel``: drop the queued ones first."""
        if cancel:
            for *_, fut in self._ready:
                fut.cancel()
            self._ready.clear()
        else:
            while self._ready or self._running:
                self._step()
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=cancel)

    def __enter__(self) -> PriorityPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.shutdown(cancel=exc_type is not None)
