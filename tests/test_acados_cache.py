"""The acados build cache: two processes building the same solver into an empty cache at
once both get a working solver, it is compiled once, and the callers' working
directory is never changed (acados' generator chdirs; it runs in a child process)."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

_CLIENT = """
import json, os, sys
import numpy as np

def _no_chdir(path):
    raise AssertionError(f"os.chdir({path!r}) in the process that uses the solver")

os.chdir = _no_chdir
from cf_overtake.dynamics import hover_state
from cf_overtake.mpc.config import MPCConfig
from cf_overtake.mpc.controller import MPC

mpc = MPC(MPCConfig(horizon=4, solver="acados-rti"))
sol = mpc.solve(hover_state((0.0, 0.0, 0.5)), np.array([0.5, 0.0, 0.5]), np.full(3, 5.0))
print(json.dumps({"built": mpc.backend.built_solver, "ok": sol.ok,
                  "u0_rpm": sol.u0_rpm.tolist()}))
"""


@pytest.mark.slow
def test_two_processes_building_the_same_solver_at_once_share_one_build(
    tmp_path: Path,
) -> None:
    env = dict(os.environ, CF_OVERTAKE_CACHE=str(tmp_path / "cache"))
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _CLIENT],
            env=env,
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-2000:]
        results.append(json.loads(out.strip().splitlines()[-1]))
    assert sorted(r["built"] for r in results) == [False, True]  # compiled exactly once
    assert all(r["ok"] for r in results)
    assert results[0]["u0_rpm"] == pytest.approx(results[1]["u0_rpm"], abs=1e-9)
    folders = list((tmp_path / "cache" / "acados").iterdir())
    assert len(folders) == 1 and (folders[0] / "BUILT").is_file()
    # The child's problem is plain JSON (nothing in the cache is unpickled), and the
    # folders are the user's own (tests/test_cache_dir.py: others' are refused).
    assert (folders[0] / "problem.json").is_file() and not list(folders[0].rglob("*.pkl"))
    for part in (tmp_path / "cache", tmp_path / "cache" / "acados", folders[0]):
        assert stat.S_IMODE(part.stat().st_mode) == 0o700, part
    # Nothing was written into the callers' working directory.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"]


def test_a_build_lock_held_by_another_process_times_out_with_an_error_naming_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from cf_overtake.cache import CACHE_ENV
    from cf_overtake.mpc import acados_cache
    from cf_overtake.mpc.acados_env import AcadosUnavailableError

    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    folder = acados_cache.cache_root() / "acados" / "k"
    with acados_cache._locked(folder):  # makes the private folders, then holds the lock
        holder = subprocess.Popen(
            [sys.executable, "-c", "import fcntl, sys, time\n"
             "f = open(sys.argv[1], 'w'); fcntl.flock(f, fcntl.LOCK_EX)\n"
             "print('held', flush=True); time.sleep(60)", str(folder / ".lock")],
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with (
            pytest.raises(AcadosUnavailableError, match=r"build lock .*\.lock.*fuser"),
            acados_cache._locked(folder, timeout_s=0.3),
        ):
            pass
    finally:
        holder.kill()
        holder.wait()
    with acados_cache._locked(folder, timeout_s=5.0):  # free again once the holder is gone
        pass
