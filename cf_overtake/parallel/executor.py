"""The executor: tasks to workers, results back in completion order, a dead worker's
task retried once, whatever the backend.

A backend only starts workers, hands one task to an idle worker and reports events
(ready, done, raised, died); the bookkeeping here is the same for all of them, so the
pool and Ray retry, fail and cancel alike.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

from cf_overtake.parallel.spec import Backend, ExecutorSpec, WorkerStartError

__all__ = ["Executor", "TaskFailure", "Event", "EventKind", "WorkerBackend", "MAX_ATTEMPTS"]

T = TypeVar("T")
R = TypeVar("R")

WorkerFactory = Callable[[], Callable[[Any], Any]]
"""Builds a worker's state once (its env and policy) and returns the function that runs
one task on it. It must be picklable (a module-level function, or a partial of one)."""

MAX_ATTEMPTS = 2
"""Runs of a task whose worker died: the first and one retry."""

_NOTHING = object()
"""What :meth:`Executor._handle` returns for an event that finishes no task."""

MAX_START_FAILURES = 3
"""Workers that may die before becoming ready (per worker slot) before the run stops."""


@dataclass(frozen=True)
class TaskFailure:
    """A task without a result.

    :param index: its position in the list given to :meth:`Executor.map`.
    :param task: the task itself.
    :param error: why (the worker's traceback, or that its worker died twice).
    :param attempts: runs started.
    """

    index: int
    task: Any
    error: str
    attempts: int


class EventKind:
    """What a backend reports about a worker."""

    READY = "ready"  # built its env and policy; idle
    DONE = "done"  # finished its task; payload: the result; idle
    RAISED = "raised"  # its task raised; payload: the traceback text; idle
    DIED = "died"  # the process / actor is gone; payload: why
    START_FAILED = "start_failed"  # the factory raised; payload: the traceback text


@dataclass(frozen=True)
class Event:
    """One thing a worker did (``index``: the task it concerns, if any)."""

    worker: int
    kind: str
    index: int | None = None
    payload: Any = None


class WorkerBackend(Protocol):
    """What a backend provides to :class:`Executor`."""

    def start_worker(self) -> int:
        """Start a worker (it reports READY, or START_FAILED / DIED); return its id."""
        ...

    def submit(self, worker: int, index: int, task: Any) -> None:
        """Give an idle worker a task."""
        ...

    def wait(self) -> list[Event]:
        """Block until at least one event."""
        ...

    def stop_worker(self, worker: int) -> None:
        """Kill a worker now (its task, if any, is abandoned)."""
        ...

    def close(self) -> None:
        """Stop every worker and release the backend."""
        ...


class Executor(Generic[T, R]):
    """Run tasks on workers that each build their state once, kept between ``map`` calls.

    :param make_worker: see :data:`WorkerFactory`.
    :param spec: the backend and its workers.
    """

    def __init__(self, make_worker: WorkerFactory, spec: ExecutorSpec | None = None) -> None:
        self.spec = spec or ExecutorSpec()
        self.spec.check()
        self._make_worker = make_worker
        self._backend: WorkerBackend | None = None
        self._inline: Callable[[Any], Any] | None = None
        self._idle: set[int] = set()
        self._starting: set[int] = set()
        self._start_failures = 0

    # ------------------------------------------------------------------ public
    def workers(self) -> int:
        """Workers this executor runs (1: in this process)."""
        if self.spec.workers is not None:
            return self.spec.workers
        if self.spec.backend is Backend.RAY:
            return self._ensure_backend().capacity()  # type: ignore[attr-defined]
        import os

        return os.cpu_count() or 1

    def map(self, tasks: Sequence[T]) -> Iterator[R | TaskFailure]:
        """Each task's result, or its :class:`TaskFailure`, in completion order.

        A task that raises is failed at once (the same task would raise again); a task
        whose worker dies is run once more on a new worker, then failed. If the caller
        stops early (Ctrl-C, an error, ``close()`` of the iterator), the workers still
        running a task are killed: what was yielded is kept, nothing keeps running.

        :raises WorkerStartError: a worker could not build its state.
        """
        tasks = list(tasks)
        if not tasks:
            return
        if self.spec.backend is Backend.POOL and self.workers() == 1:
            yield from self._map_inline(tasks)
            return
        backend = self._ensure_backend()
        wanted = min(self.workers(), len(tasks))
        while len(self._idle) + len(self._starting) < wanted:
            self._starting.add(backend.start_worker())
        pending: deque[int] = deque(range(len(tasks)))
        attempts = [0] * len(tasks)
        running: dict[int, int] = {}
        remaining = len(tasks)
        try:
            while remaining:
                self._dispatch(backend, tasks, pending, attempts, running)
                for ev in backend.wait():
                    outcome = self._handle(backend, ev, tasks, pending, attempts, running)
                    if outcome is not _NOTHING:
                        remaining -= 1
                        yield outcome
        finally:
            for worker in list(running):  # abandoned: stop them, fresh ones next time
                backend.stop_worker(worker)
            running.clear()

    def close(self) -> None:
        """Stop every worker."""
        if self._backend is not None:
            self._backend.close()
            self._backend = None
        self._inline = None
        self._idle.clear()
        self._starting.clear()

    def __enter__(self) -> Executor[T, R]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _map_inline(self, tasks: list[T]) -> Iterator[R | TaskFailure]:
        import traceback

        if self._inline is None:
            self._inline = self._make_worker()
        for i, task in enumerate(tasks):
            try:
                result = self._inline(task)
            except Exception:  # reported like a worker's; Ctrl-C propagates
                yield TaskFailure(i, task, traceback.format_exc(), 1)
                continue
            yield result

    def _ensure_backend(self) -> WorkerBackend:
        if self._backend is None:
            if self.spec.backend is Backend.RAY:
                from cf_overtake.parallel.ray_backend import RayBackend

                self._backend = RayBackend(self._make_worker, self.spec)
            else:
                from cf_overtake.parallel.process_pool import ProcessBackend

                self._backend = ProcessBackend(self._make_worker)
        return self._backend

    def _dispatch(self, backend: WorkerBackend, tasks: list[T], pending: deque[int],
                  attempts: list[int], running: dict[int, int]) -> None:  # fmt: skip
        while pending and self._idle:
            worker, index = self._idle.pop(), pending.popleft()
            attempts[index] += 1
            running[worker] = index
            backend.submit(worker, index, tasks[index])

    def _handle(self, backend: WorkerBackend, ev: Event, tasks: list[T], pending: deque[int],
                attempts: list[int], running: dict[int, int]) -> Any:  # fmt: skip
        """Book one event; return a task's outcome (result or TaskFailure) if it has one
        now, else ``_NOTHING``."""
        match ev.kind:
            case EventKind.READY:
                self._starting.discard(ev.worker)
                self._idle.add(ev.worker)
                return _NOTHING
            case EventKind.DONE | EventKind.RAISED:
                index = running.pop(ev.worker)
                self._idle.add(ev.worker)
                if ev.kind == EventKind.DONE:
                    return ev.payload
                return TaskFailure(index, tasks[index], str(ev.payload), attempts[index])
            case EventKind.START_FAILED:
                self.close()
                raise WorkerStartError(f"a worker could not start: {ev.payload}")
            case EventKind.DIED:
                backend.stop_worker(ev.worker)
                self._idle.discard(ev.worker)
                if ev.worker in self._starting:
                    self._starting.discard(ev.worker)
                    self._start_failures += 1
                    if self._start_failures > MAX_START_FAILURES * max(self.workers(), 1):
                        self.close()
                        raise WorkerStartError(f"workers keep dying while starting: {ev.payload}")
                self._starting.add(backend.start_worker())
                index = running.pop(ev.worker, None)
                if index is None:
                    return _NOTHING
                if attempts[index] < MAX_ATTEMPTS:
                    pending.appendleft(index)
                    return _NOTHING
                return TaskFailure(
                    index, tasks[index],
                    f"its worker died on each of {attempts[index]} attempts ({ev.payload})",
                    attempts[index],
                )  # fmt: skip
            case _:  # pragma: no cover - a backend bug
                raise RuntimeError(f"unknown worker event {ev.kind!r}")
