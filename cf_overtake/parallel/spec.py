"""Which backend runs the tasks, with how many workers, and the errors of a backend."""

from __future__ import annotations

import enum
import os
import socket
from dataclasses import dataclass
from urllib.parse import urlsplit

__all__ = [
    "Backend",
    "ExecutorSpec",
    "BackendUnavailableError",
    "WorkerStartError",
    "RAY_ADDRESS_ENV",
    "RAY_INSTALL_HINT",
]

RAY_ADDRESS_ENV = "RAY_ADDRESS"
"""Ray's own environment variable of a cluster address, used when no address is given."""

RAY_INSTALL_HINT = "install it with: pip install 'cf-overtake[ray]'"

CONNECT_TIMEOUT_S = 3.0
"""How long a cluster address may take to accept a TCP connection (s) before it is
refused; ray.init itself retries for about a minute."""


class BackendUnavailableError(ValueError):
    """The backend asked for cannot run here (Ray missing, an address that does not
    answer). A ``ValueError``: the command lines report it in one line and exit 2."""


class WorkerStartError(RuntimeError):
    """A worker could not build its env or policy (the same error would hit every task)."""


class Backend(enum.StrEnum):
    """Where tasks run."""

    POOL = "pool"
    """Spawned processes on this machine (nothing beyond the project's dependencies)."""
    RAY = "ray"
    """Ray actors: a local Ray started for the run, or a running cluster."""


@dataclass(frozen=True)
class ExecutorSpec:
    """How to run a list of tasks.

    :param backend: ``pool`` or ``ray``.
    :param workers: worker processes / actors; None: this machine's cores (pool) or the
        cluster's CPUs (Ray). ``1`` with the pool runs the tasks in this process.
    :param ray_address: a Ray cluster to join (``host:port``, ``ray://host:port`` or
        ``auto``); None: ``$RAY_ADDRESS`` if set, else a local Ray started for the run.
        Giving an address implies the Ray backend.
    """

    backend: Backend = Backend.POOL
    workers: int | None = None
    ray_address: str | None = None

    def __post_init__(self) -> None:
        try:
            backend = Backend(self.backend)
        except ValueError:
            names = [b.value for b in Backend]
            raise ValueError(f"backend must be one of {names}, got {self.backend!r}") from None
        if self.ray_address is not None:
            backend = Backend.RAY
        object.__setattr__(self, "backend", backend)
        w = self.workers
        if w is not None and (isinstance(w, bool) or not isinstance(w, int) or w < 1):
            raise ValueError(f"workers must be an integer >= 1, got {w!r}")

    def address(self) -> str | None:
        """The cluster address Ray joins (the given one, else ``$RAY_ADDRESS``), or None
        for a local Ray."""
        return self.ray_address or os.environ.get(RAY_ADDRESS_ENV) or None

    def check(self) -> None:
        """Refuse, fast and before any work, a backend that cannot run: Ray not
        installed, or a cluster address that is malformed or does not answer.

        :raises BackendUnavailableError: saying what to do.
        """
        if self.backend is not Backend.RAY:
            return
        try:
            import ray  # noqa: F401
        except ImportError:
            hint = f"the Ray backend needs Ray: {RAY_INSTALL_HINT}"
            raise BackendUnavailableError(hint) from None
        address = self.address()
        if address is not None and address not in ("auto", "local"):
            check_reachable(address)


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """``address`` (``host:port`` or ``ray://host:port``) accepts a TCP connection.

    :raises BackendUnavailableError: a malformed address, or nothing answering there.
    """
    parts = urlsplit(address if "://" in address else f"gcs://{address}")
    what = f"Ray address {address!r}"
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host = port = None
    if parts.scheme not in ("gcs", "ray") or not host or port is None:
        raise BackendUnavailableError(
            f"{what} is not host:port or ray://host:port (e.g. 10.0.0.5:6379, printed by "
            "`ray start --head`)"
        )
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as e:
        reason = "timed out" if isinstance(e, TimeoutError) else (e.strerror or str(e))
        raise BackendUnavailableError(
            f"{what} does not answer ({reason}): start the cluster with `ray start --head` "
            "on its head node and pass the address it prints"
        ) from None
