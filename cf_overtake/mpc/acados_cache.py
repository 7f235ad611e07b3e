"""The build cache of generated acados solvers, safe for processes building at once.

acados generates C code for a problem and compiles it; that happens once per problem
(config + parameters + the code that shapes the OCP), into
``cache_root()/acados/<key>/``. A file lock on that folder serialises the processes that
want the same solver: the first builds it and leaves a ``BUILT`` marker, the others wait
and then only load the compiled library.

The build runs in a child process (``python -m cf_overtake.mpc.acados_cache <folder>``):
acados' code generator changes the working directory while it writes files, which is
process-global, so it never happens in the caller's process (where other threads may
resolve relative paths). The caller loads the finished solver with absolute paths only
(``code_export_directory`` and ``json_file``), no ``os.chdir``.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import fcntl
import hashlib
import io
import json
import logging
import os
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from cf_overtake.cache import cache_dir, check_private, private_dir
from cf_overtake.mpc.acados_env import AcadosUnavailableError, acados_install_dir, acados_template
from cf_overtake.mpc.acados_ocp import build_ocp
from cf_overtake.mpc.config import MPCConfig
from cf_overtake.mpc.problem import ProblemData
from cf_overtake.params import CrazyflieParams, FirmwareParams

__all__ = ["cache_root", "problem_key", "solver_folder", "load_solver"]

log = logging.getLogger(__name__)

_SOURCES = (
    "dynamics.py",
    "quaternion.py",
    "mpc/acados_ocp.py",
    "mpc/problem.py",
    "mpc/attitude_model.py",
)
"""Package files whose text the generated code depends on (part of the cache key)."""

_JSON = "acados_ocp.json"
_BUILT = "BUILT"
_PROBLEM = "problem.json"
_PARENT = "CF_OVERTAKE_BUILD_PARENT"
LOCK_TIMEOUT_S = 900.0
"""How long a process waits for another one's build of the same solver (s) before it
gives up with an error naming the lock (a build takes 5-20 s, minutes on a loaded
machine; a lock held longer belongs to a process that hangs)."""
_LOCK_POLL_S = 0.1


def cache_root() -> Path:
    """Folder for generated solvers: the project's cache folder
    (:func:`cf_overtake.cache.cache_dir`; absolute)."""
    return cache_dir()


def problem_key(problem: ProblemData) -> str:
    """Hash (16 hex digits) of everything the generated code depends on."""
    pkg = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    h.update(json.dumps(problem.config.to_dict(), sort_keys=True).encode())
    h.update(repr(problem.params).encode())
    h.update(str(acados_install_dir()).encode())
    for name in _SOURCES:
        h.update((pkg / name).read_bytes())
    return h.hexdigest()[:16]


def solver_folder(problem: ProblemData) -> Path:
    """The cache folder of ``problem``'s solver (it may not exist yet)."""
    return cache_root() / "acados" / problem_key(problem)


@contextlib.contextmanager
def _locked(folder: Path, timeout_s: float | None = None) -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (waits up to ``timeout_s``, default
    :data:`LOCK_TIMEOUT_S`, while another process holds it); the folder and the ones
    above it in the cache are the user's own (mode 0o700 when created here, see
    :func:`cf_overtake.cache.check_private`).

    :raises AcadosUnavailableError: the lock was not free within the timeout.
    """
    for part in (folder.parent.parent, folder.parent, folder):  # cache, acados/, solver
        private_dir(part, "acados solver cache folder")
    fd = os.open(folder / ".lock", os.O_WRONLY | os.O_CREAT, 0o600)
    with os.fdopen(fd, "w") as lock:
        _acquire(lock, folder / ".lock", timeout_s)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _acquire(lock: Any, path: Path, timeout_s: float | None) -> None:
    """Take the exclusive ``flock`` of the open file ``lock``, polling, for at most
    ``timeout_s`` (s; None: :data:`LOCK_TIMEOUT_S`); say once when it has to wait."""
    limit = LOCK_TIMEOUT_S if timeout_s is None else float(timeout_s)
    deadline = time.monotonic() + limit
    said = False
    while True:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            pass
        now = time.monotonic()
        if now >= deadline:
            raise AcadosUnavailableError(
                f"another process has held the acados build lock {path} for over "
                f"{limit:.0f} s: find it with `fuser {path}` and stop it, or clear the "
                f"cache folder {path.parent} if no process is building"
            )
        if not said:
            log.warning("waiting for another process building the solver in %s", path.parent)
            said = True
        time.sleep(min(_LOCK_POLL_S, max(deadline - now, 0.0)))


def _check_tree(folder: Path) -> None:
    """Every folder and file under ``folder`` (the compiled library acados loads, its
    JSON, ...) is the user's own and not writable by group or others.

    :raises UntrustedCacheError: naming the first one that is not.
    """
    check_private(folder, "acados solver folder")
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in (*dirnames, *filenames):
            check_private(Path(dirpath) / name, "file in the acados solver cache")


def _drop_group_other_write(folder: Path) -> None:
    """Clear the group/other write bits this process's umask left on what the build
    just wrote (e.g. umask 002), so that :func:`_check_tree` accepts it."""
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in (*dirnames, *filenames):
            path = Path(dirpath) / name
            mode = path.lstat().st_mode
            if not stat.S_ISLNK(mode) and mode & 0o022:
                path.chmod(stat.S_IMODE(mode) & ~0o022)


def load_solver(problem: ProblemData) -> tuple[Any, bool]:
    """The compiled acados solver of ``problem``, built first if the cache lacks it.

    A cache folder, solver folder or file in it that is not the user's own, or that
    its group or others may write to, is refused before anything is loaded (it could
    hold another user's code).

    :returns: ``(AcadosOcpSolver, built)``: ``built`` is True when this call compiled it.
    :raises AcadosUnavailableError: the build or the load failed (the message says how
        to recover).
    :raises cf_overtake.cache.UntrustedCacheError: see above (the message says what to do).
    """
    folder = solver_folder(problem)
    with _locked(folder):
        built_now = not (folder / _BUILT).is_file()
        if built_now:
            log.warning(
                "Building the acados MPC solver (first use of this configuration, ~5-20 s) into %s",
                folder,
            )
            t0 = time.perf_counter()
            _build_in_child(problem, folder)
            (folder / _BUILT).write_text(f"{time.perf_counter() - t0:.1f} s\n")
            _drop_group_other_write(folder)
        _check_tree(folder)
        try:
            solver = _load(problem, folder, generate=False)
        except Exception as e:  # acados raises bare Exceptions and OSErrors
            (folder / _BUILT).unlink(missing_ok=True)
            raise AcadosUnavailableError(
                f"could not load the acados MPC solver in {folder} ({type(e).__name__}: "
                f"{e}); delete that folder to rebuild it, or use solver='ipopt' (slower, "
                "no compilation)."
            ) from e
    return solver, built_now


def _load(problem: ProblemData, folder: Path, *, generate: bool) -> Any:
    """``AcadosOcpSolver`` from ``folder`` (generating and compiling it first if asked);
    acados' console output is swallowed."""
    at = acados_template()
    ocp = build_ocp(problem, folder)
    with contextlib.redirect_stdout(io.StringIO()):
        return at.AcadosOcpSolver(
            ocp,
            json_file=str(folder / _JSON),
            generate=generate,
            build=generate,
            verbose=False,
        )


def _build_in_child(problem: ProblemData, folder: Path) -> None:
    """Generate and compile the solver into ``folder`` in a child Python process."""
    description = {
        "config": problem.config.to_dict(),
        "params": dataclasses.asdict(problem.params),
        "firmware": dataclasses.asdict(problem.firmware),
    }
    (folder / _PROBLEM).write_text(json.dumps(description, indent=1))
    env = dict(os.environ)
    package_parent = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [package_parent, env.get("PYTHONPATH")]))
    done = _run_build([sys.executable, "-m", "cf_overtake.mpc.acados_cache", str(folder)],
                      folder, env)  # fmt: skip
    if done.returncode != 0:
        tail = "\n".join((done.stderr or done.stdout).strip().splitlines()[-15:])
        raise AcadosUnavailableError(
            f"could not generate and compile the acados MPC solver in {folder}. It needs "
            "gcc and make on the PATH; delete that folder to rebuild, or use "
            f"solver='ipopt' (slower, no compilation). The build said:\n{tail}"
        )


def _run_build(argv: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    """Run the build child in its own process group (with its ``make`` and ``cc``), which
    is killed if this process is interrupted (Ctrl-C) or fails while it waits; if this
    process is killed instead, the child kills its group (:func:`_die_with_parent`)."""
    env = {**env, _PARENT: str(os.getpid())}
    proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    try:
        out, err = proc.communicate()
    except BaseException:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


def _die_with_parent() -> None:
    """In the build child (Linux): when the process that started it dies (e.g. a worker
    killed by its pool), kill this process group, so no ``make``/``cc`` is orphaned."""
    if not sys.platform.startswith("linux"):
        return
    signal.signal(signal.SIGTERM, lambda *_: os.killpg(0, signal.SIGKILL))
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    if str(os.getppid()) != os.environ.get(_PARENT, str(os.getppid())):  # already gone
        os.killpg(0, signal.SIGKILL)


def _problem_of(description: dict[str, Any]) -> ProblemData:
    """The problem written by :func:`_build_in_child` (plain JSON: no pickle in the
    cache), the tuples of the parameters restored."""

    def rebuild(cls: Any, values: dict[str, Any]) -> Any:
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

    return ProblemData(
        MPCConfig.from_dict(description["config"], "acados build problem"),
        rebuild(CrazyflieParams, description["params"]),
        rebuild(FirmwareParams, description["firmware"]),
    )


def _child_main(folder: Path) -> None:
    """Build the solver described by ``folder/problem.json`` into ``folder``."""
    _load(_problem_of(json.loads((folder / _PROBLEM).read_text())), folder, generate=True)


if __name__ == "__main__":
    _die_with_parent()
    _child_main(Path(sys.argv[1]).resolve())
