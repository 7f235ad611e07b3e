"""The executor of episode-shaped work (cf_overtake.parallel): the same records from
every backend and worker count, a dead worker's task retried once then failed by its
seed, running tasks stopped when the caller stops, and a bad Ray address refused in one
line before anything runs.

The Ray tests start one local Ray (2 CPUs, no dashboard) for the module.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from unittest.mock import patch

import pytest

from cf_overtake.parallel import (
    MAX_ATTEMPTS,
    BackendUnavailableError,
    Executor,
    ExecutorSpec,
    TaskFailure,
    WorkerStartError,
)


# ---------------------------------------------------------------- toy workers
def _toy_worker(marker_dir: str | None = None, fail_to_start: bool = False):  # noqa: ANN202
    """A worker whose tasks are (what, n): 'square' n*n; 'pid' its process id; 'raise';
    'die_once' exits its process the first time (a marker file remembers); 'die'
    always exits; 'sleep' sleeps n seconds."""
    if fail_to_start:
        raise RuntimeError("no env here")
    built_in = os.getpid()

    def run(task: tuple[str, float]) -> object:
        what, n = task
        match what:
            case "square":
                return (n * n, built_in == os.getpid())
            case "pid":
                return os.getpid()
            case "raise":
                raise ValueError(f"bad task {n}")
            case "die_once":
                marker = Path(str(marker_dir)) / f"died-{n}"
                if not marker.exists():
                    marker.write_text("")
                    os._exit(3)
                return "survived"
            case "die":
                os._exit(3)
            case "add_in_place":  # n: an array, written in place (a network's buffers)
                n += 1
                return n
            case "sleep":
                (Path(str(marker_dir)) / f"sleeping-{os.getpid()}").write_text("")
                time.sleep(n)
                return os.getpid()
        raise AssertionError(what)

    return run


def _run_all(executor: Executor, tasks: list) -> list:
    return list(executor.map(tasks))


# ---------------------------------------------------------------- local pool
def test_pool_gives_the_same_records_with_one_or_two_workers_and_builds_each_worker_once() -> None:
    tasks = [("square", n) for n in range(7)]
    with Executor(_toy_worker, ExecutorSpec("pool", 1)) as inline:
        one = _run_all(inline, tasks)
    with Executor(_toy_worker, ExecutorSpec("pool", 2)) as pool:
        two = _run_all(pool, tasks)
        again = _run_all(pool, tasks)  # the workers are kept between map calls
        pids = {p for p in _run_all(pool, [("pid", 0)] * 6)}
    assert one == [(n * n, True) for n in range(7)]
    assert sorted(two) == one == sorted(again)  # completion order; same records
    assert len(pids) <= 2 and os.getpid() not in pids


@pytest.mark.slow
def test_pool_retries_a_task_whose_worker_died_once_then_fails_it(tmp_path: Path) -> None:
    tasks = [("square", 2), ("die_once", 1), ("die", 0), ("square", 3)]
    with Executor(partial(_toy_worker, str(tmp_path)), ExecutorSpec("pool", 2)) as ex:
        out = _run_all(ex, tasks)
        after = _run_all(ex, [("square", 4)])  # dead workers were replaced
    failures = [o for o in out if isinstance(o, TaskFailure)]
    assert sorted(o for o in out if not isinstance(o, TaskFailure) and o != "survived") == [
        (4, True),
        (9, True),
    ]
    assert "survived" in out
    assert len(failures) == 1 and failures[0].task == ("die", 0)
    assert failures[0].attempts == MAX_ATTEMPTS and "died" in failures[0].error
    assert after == [(16, True)]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_task_that_raises_fails_at_once_with_its_error(workers: int) -> None:
    with Executor(_toy_worker, ExecutorSpec("pool", workers)) as ex:
        out = _run_all(ex, [("raise", 5), ("square", 1)])
    failure = next(o for o in out if isinstance(o, TaskFailure))
    assert failure.index == 0 and failure.attempts == 1 and "bad task 5" in failure.error
    assert (1, True) in out


def test_a_worker_that_cannot_start_is_an_error_not_a_retry() -> None:
    with (
        Executor(partial(_toy_worker, None, True), ExecutorSpec("pool", 2)) as ex,
        pytest.raises(WorkerStartError, match="no env here"),
    ):
        _run_all(ex, [("square", 1)] * 3)


@pytest.fixture
def default_ctrl_c() -> Iterator[None]:
    """Ctrl-C raises KeyboardInterrupt, as in a user's script, whatever the test
    runner's process had set (restored afterwards)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.slow
@pytest.mark.usefixtures("default_ctrl_c")
def test_ctrl_c_kills_the_running_tasks_and_the_workers_restart_next_time(
    tmp_path: Path,
) -> None:
    def press_ctrl_c_when_both_sleep() -> None:
        while len(list(tmp_path.glob("sleeping-*"))) < 2:
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT)

    finished: list = []
    with Executor(partial(_toy_worker, str(tmp_path)), ExecutorSpec("pool", 2)) as ex:
        threading.Thread(target=press_ctrl_c_when_both_sleep, daemon=True).start()
        with pytest.raises(KeyboardInterrupt):
            for outcome in ex.map([("sleep", 60.0), ("sleep", 60.0)]):
                finished.append(outcome)
        sleepers = [int(p.name.split("-")[1]) for p in tmp_path.glob("sleeping-*")]
        assert finished == [] and len(sleepers) == 2
        assert not any(_alive(pid) for pid in sleepers)  # killed, not left sleeping
        assert _run_all(ex, [("square", 5)]) == [(25, True)]


def _alive(pid: int) -> bool:
    """``pid`` runs (a zombie, killed but not yet reaped, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


# ---------------------------------------------------------------- Ray
@pytest.fixture(scope="module")
def local_ray():  # noqa: ANN201
    """One local Ray for the module (2 CPUs, no dashboard, on 127.0.0.1 only: the
    project's own start); the executors join it."""
    ray = pytest.importorskip("ray")
    from ray import cloudpickle

    from cf_overtake.parallel.ray_backend import start_local_ray

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # actors cannot import tests/
    start_local_ray(num_cpus=2, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_ray_retries_a_task_whose_actor_died_once_then_fails_it(local_ray, tmp_path: Path) -> None:
    tasks = [("square", 2), ("die_once", 1), ("die", 0), ("square", 3)]
    with Executor(partial(_toy_worker, str(tmp_path)), ExecutorSpec("ray", 2)) as ex:
        out = _run_all(ex, tasks)
        after = _run_all(ex, [("square", 4)])
    failures = [o for o in out if isinstance(o, TaskFailure)]
    assert {(4, True), (9, True), "survived"} <= {o for o in out if o not in failures}
    assert len(failures) == 1 and failures[0].task == ("die", 0)
    assert failures[0].attempts == MAX_ATTEMPTS
    assert after == [(16, True)]
    assert local_ray.is_initialized()  # a Ray it did not start is left running


@pytest.mark.slow
def test_ray_tasks_and_records_hold_writable_arrays_like_the_pools(local_ray) -> None:
    import numpy as np

    with Executor(_toy_worker, ExecutorSpec("ray", 1)) as ex:
        (out,) = _run_all(ex, [("add_in_place", np.zeros(3))])
    assert not isinstance(out, TaskFailure), out.error
    out += 1  # the record is writable too
    assert out.tolist() == [2.0, 2.0, 2.0]


@pytest.mark.slow
def test_pool_and_ray_give_identical_episodes_on_a_short_evaluation(local_ray) -> None:
    from cf_overtake.evaluate import EvalConfig, evaluate

    def run(**kw: object) -> dict:
        config = EvalConfig(policy="mpc", scenario="overtake", episodes=3, seed=1000,
                            max_steps=60, workers=2, **kw)  # fmt: skip
        return evaluate(config, progress=False)

    pool, ray = run(backend="pool"), run(backend="ray")
    timing = ("compute_ms", "wall_time_s", "config")

    def same(metrics: dict) -> str:  # JSON text: NaN equals NaN
        return json.dumps({k: v for k, v in metrics.items() if k not in timing}, sort_keys=True)

    assert [e["seed"] for e in pool["per_episode"]] == [1000, 1001, 1002]
    assert same(pool) == same(ray)
    assert ray["config"]["backend"] == "ray" and ray["episodes_failed"] == []


# ---------------------------------------------------------------- bad addresses
@pytest.mark.parametrize("script", ["evaluate", "distill"])
@pytest.mark.parametrize(
    ("address", "message"),
    [("127.0.0.1:1", "does not answer"), ("head-node", "not host:port"),
     ("ray://:10001", "not host:port")],
)  # fmt: skip
def test_a_bad_ray_address_is_one_line_and_exit_2_before_anything_runs(
    script: str, address: str, message: str, load_script, capsys, tmp_path: Path
) -> None:
    ray = pytest.importorskip("ray")  # an optional extra
    out = tmp_path / "out"
    where = ["--json", str(out)] if script == "evaluate" else ["--quick", "--run-dir", str(out)]
    argv = ["--ray-address", address, "--quiet", *where]
    # Refused by our connection check, before Ray is asked to join (and retries for long).
    with patch.object(ray, "init", side_effect=AssertionError("ray.init was called")) as init:
        assert load_script(script).main(argv) == 2
    init.assert_not_called()
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()  # nothing ran, nothing was written


@pytest.mark.slow
def test_distillation_rollouts_are_the_same_records_on_ray_as_in_process(local_ray) -> None:
    import numpy as np

    from cf_overtake.distill import RolloutPool, collect, quick_config

    def records(**kw: object) -> list:
        config = quick_config(episodes_per_iteration=3, max_episode_steps=15, **kw)
        with RolloutPool(config) as pool:
            return collect(pool, config, 0, None, progress=False)

    inline, ray = records(workers=1), records(workers=2, backend="ray")
    assert [r.seed for r in inline] == [r.seed for r in ray] and len(inline) == 3
    for a, b in zip(inline, ray, strict=True):
        for name in ("observations", "expert_actions", "label_ok", "expert_applied"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert (a.family, a.steps, a.min_separation_m) == (b.family, b.steps, b.min_separation_m)


def test_ray_address_from_the_environment_is_checked_too(monkeypatch) -> None:
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")
    pytest.importorskip("ray")
    with pytest.raises(BackendUnavailableError, match="127.0.0.1:1"):
        ExecutorSpec("ray").check()
    assert ExecutorSpec("pool").address() == "127.0.0.1:1"  # only the Ray backend joins it
    ExecutorSpec("pool").check()  # the default needs nothing


def test_ray_missing_says_how_to_install_it(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(BackendUnavailableError, match=r"cf-overtake\[ray\]"):
        ExecutorSpec("ray").check()
    with pytest.raises(ValueError, match="backend must be one of"):
        ExecutorSpec("dask")
