"""scripts/benchmark.py: argument errors are one line and exit 2, before any measurement."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["env", "--seconds", "0"], "--seconds"),
        (["env", "--seconds", "nan"], "--seconds"),
        (["env", "--worlds", "0,64"], "--worlds"),
        (["env", "--json", "/proc/bench.json"], "cannot write"),
        (["policy", "--student", "/nonexistent/s.zip"], "no such file"),
        (["policy", "--student", "mcp"], "--student"),
        (["nope"], "invalid choice"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(
    argv: list[str], message: str, load_script, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exited:
        raise SystemExit(load_script("benchmark").main(argv))
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err


def test_defaults_are_the_benchmark_functions_own(load_script) -> None:
    import inspect

    from cf_overtake.envs.benchmark import run_env_benchmark

    args = load_script("benchmark").build_parser().parse_args(["env"])
    defaults = inspect.signature(run_env_benchmark).parameters
    assert args.seconds == defaults["duration_s"].default
    assert tuple(args.worlds) == tuple(defaults["worlds"].default)
