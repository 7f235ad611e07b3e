"""Episode-shaped work in parallel: one executor, two backends.

A task (for instance a seed, with the scenario, policy and env config its worker was
built for) goes to a worker that built its env and policy once and runs many tasks;
its record comes back in completion order, so callers aggregate in an order that does
not depend on the backend (sort by seed or episode).

==================  =================================================================
``pool``            spawned processes on this machine (the default; nothing to install)
``ray``             Ray actors: ``--ray`` starts a local Ray, ``--ray-address ADDRESS``
                    (or ``$RAY_ADDRESS``) joins a running cluster (``cf-overtake[ray]``)
==================  =================================================================

A task whose worker dies runs once more on a new worker, then comes back as a
:class:`TaskFailure`; a task that raises is a failure at once. When the caller stops
(Ctrl-C) the running tasks are cancelled and what finished is kept.
"""

from cf_overtake.parallel.executor import MAX_ATTEMPTS, Executor, TaskFailure
from cf_overtake.parallel.spec import (
    Backend,
    BackendUnavailableError,
    ExecutorSpec,
    WorkerStartError,
)

__all__ = [
    "Executor",
    "ExecutorSpec",
    "Backend",
    "TaskFailure",
    "BackendUnavailableError",
    "WorkerStartError",
    "MAX_ATTEMPTS",
]
