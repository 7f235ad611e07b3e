"""The local backend: spawned worker processes, one pipe each.

Each worker holds one task at a time, so when a process dies the task it was running
is known (a ``ProcessPoolExecutor`` breaks as a whole and cannot say which).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import traceback
from multiprocessing.connection import Connection, wait
from typing import Any

from cf_overtake.parallel.executor import Event, EventKind, WorkerFactory

__all__ = ["ProcessBackend", "worker_process_setup"]


def worker_process_setup() -> None:
    """What every worker process does first: leave Ctrl-C to the parent (which stops the
    workers; a worker would only print a traceback from inside the solver), render
    headless, one torch thread (two spin-wait on 2-core machines)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def _worker_main(make_worker: WorkerFactory, conn: Connection) -> None:
    worker_process_setup()
    try:
        run = make_worker()
    except Exception:
        conn.send((EventKind.START_FAILED, None, traceback.format_exc()))
        return
    conn.send((EventKind.READY, None, None))
    while True:
        try:
            message = conn.recv()
        except EOFError:  # the parent is gone
            return
        if message is None:
            return
        index, task = message
        try:
            reply = (EventKind.DONE, index, run(task))
        except Exception:
            reply = (EventKind.RAISED, index, traceback.format_exc())
        conn.send(reply)


class ProcessBackend:
    """Worker processes on this machine (spawned: no state inherited from the parent).

    :param make_worker: builds a worker's state in its process.
    """

    def __init__(self, make_worker: WorkerFactory) -> None:
        self._make_worker = make_worker
        self._ctx = mp.get_context("spawn")
        self._procs: dict[int, Any] = {}
        self._conns: dict[int, Connection] = {}
        self._next = 0

    def start_worker(self) -> int:
        """Spawn a worker process."""
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(target=_worker_main, args=(self._make_worker, child),
                                 daemon=True)  # fmt: skip
        proc.start()
        child.close()
        worker, self._next = self._next, self._next + 1
        self._procs[worker], self._conns[worker] = proc, parent
        return worker

    def submit(self, worker: int, index: int, task: Any) -> None:
        """Send the task down the worker's pipe."""
        with contextlib.suppress(OSError, EOFError):  # it died: wait() reports that
            self._conns[worker].send((index, task))

    def wait(self) -> list[Event]:
        """Messages and deaths of the workers (a message before a death: a worker that
        sent its result and then died still delivers the result)."""
        by_handle: dict[Any, int] = {}
        for worker, conn in self._conns.items():
            by_handle[conn] = worker
            by_handle[self._procs[worker].sentinel] = worker
        events: list[Event] = []
        dead: set[int] = set()
        for handle in wait(list(by_handle)):
            worker = by_handle[handle]
            if worker in dead or worker not in self._conns:
                continue
            conn = self._conns[worker]
            try:
                while conn.poll():
                    kind, index, payload = conn.recv()
                    events.append(Event(worker, kind, index, payload))
            except (EOFError, OSError):
                pass
            if not self._procs[worker].is_alive():
                code = self._procs[worker].exitcode
                dead.add(worker)
                events.append(Event(worker, EventKind.DIED, None, f"exit code {code}"))
        return events

    def stop_worker(self, worker: int) -> None:
        """Kill the worker's process."""
        proc, conn = self._procs.pop(worker, None), self._conns.pop(worker, None)
        if conn is not None:
            conn.close()
        if proc is not None:
            if proc.is_alive():
                proc.kill()
            proc.join(timeout=5)

    def close(self) -> None:
        """Ask idle workers to leave, kill the rest."""
        for conn in self._conns.values():
            with contextlib.suppress(OSError, EOFError):
                conn.send(None)
        for worker in list(self._procs):
            self._procs[worker].join(timeout=0.5)
            self.stop_worker(worker)
