"""The acados build child (``make``/``cc`` under it) never outlives the process that
started it: Ctrl-C there kills the build's process group, and so does its death (a pool
worker ignores Ctrl-C and is killed by its parent). A ``sleep`` stands in for ``cc``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux prctl")

_PARENT = """
import os, signal, sys
from pathlib import Path
if sys.argv[1] == "ignore-ctrl-c":  # what a pool worker does
    signal.signal(signal.SIGINT, signal.SIG_IGN)
else:  # a user's script, whatever disposition the test runner's process left to inherit
    signal.signal(signal.SIGINT, signal.default_int_handler)
from cf_overtake.mpc import acados_cache
child = (
    "from cf_overtake.mpc.acados_cache import _die_with_parent; _die_with_parent(); "
    "import subprocess, sys; p = subprocess.Popen(['sleep', '300']); "
    "open(sys.argv[1] + '.tmp', 'w').write(str(p.pid)); "
    "os = __import__('os'); os.replace(sys.argv[1] + '.tmp', sys.argv[1]); p.wait()"
)
acados_cache._run_build([sys.executable, "-c", child, sys.argv[2]], Path.cwd(), dict(os.environ))
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state not in ("Z", "X")


def _wait_for(predicate, what: str, limit_s: float = 60.0) -> None:  # noqa: ANN001
    deadline = time.monotonic() + limit_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.05)


@pytest.mark.parametrize(
    "mode, sig",
    [("ignore-ctrl-c", signal.SIGKILL), ("default", signal.SIGINT)],
    ids=["parent-killed", "ctrl-c-in-parent"],
)
def test_the_build_group_dies_with_its_parent(tmp_path: Path, mode: str, sig: int) -> None:
    pid_file = tmp_path / "grandchild.pid"
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT, mode, str(pid_file)],
        cwd=tmp_path,
        stderr=subprocess.DEVNULL,
    )
    try:
        _wait_for(pid_file.exists, "the build child to start its compiler")
        grandchild = int(pid_file.read_text())
        assert _alive(grandchild)
        os.kill(parent.pid, sig)
        parent.wait(timeout=60)
        _wait_for(lambda: not _alive(grandchild), "the compiler to be killed")
    finally:
        if parent.poll() is None:
            parent.kill()
        if pid_file.exists() and _alive(int(pid_file.read_text())):
            os.kill(int(pid_file.read_text()), signal.SIGKILL)
