"""Student files load without unpickling: the JSON description and the weights only.

An SB3 zip runs code when ``PPO.load`` unpickles its ``data`` entries; the loader behind
``load_policy`` never does, refuses anything it does not expect (one line naming why),
and opens foreign SB3 zips only with the documented opt-in ``trust_pickle=True``.
"""

from __future__ import annotations

import base64
import io
import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import cf_overtake  # noqa: F401  (registers the env)
from cf_overtake.policies import load_policy
from cf_overtake.policies.student import STUDENT_META_KEY, StudentPolicy
from cf_overtake.policies.student_file import (
    DESCRIPTION_MEMBER,
    StudentFileError,
    add_description,
    read_description,
    read_student,
    save_student,
)

torch.set_num_threads(1)  # docs/software.md §2 (the tests build PPO models)

ROOT = Path(__file__).resolve().parents[1]


class _Payload:
    """Unpickling this creates ``marker`` (what a shell command could do instead)."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self) -> tuple[Any, tuple[str, str]]:
        return (open, (self.marker, "w"))


def _random_observations(n: int = 300, seed: int = 0) -> np.ndarray:
    space = gym.make("CfOvertake-v0").observation_space
    rng = np.random.default_rng(seed)
    return rng.uniform(0.3 * space.low, 0.3 * space.high, (n, space.shape[0])).astype(np.float32)


def _ppo(hidden: tuple[int, ...] = (16, 16)) -> Any:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cf_overtake.policies.canonical import CANONICAL_SIZE
    from cf_overtake.policies.student_network import student_policy_kwargs

    env = DummyVecEnv([lambda: gym.make("CfOvertake-v0")])
    kwargs = student_policy_kwargs([0.1] * CANONICAL_SIZE, [0.5] * CANONICAL_SIZE, hidden)
    torch.manual_seed(0)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, device="cpu", seed=0,
                policy_kwargs=kwargs)  # fmt: skip
    with torch.no_grad():  # non-trivial actions
        model.policy.action_net.weight.mul_(50.0)
    setattr(model, STUDENT_META_KEY, {"env_options": {"action_delay_steps": 1}})
    return model


@pytest.fixture(scope="module")
def student(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A student saved the way cf_overtake.distill saves one (with its description)."""
    path = tmp_path_factory.mktemp("student") / "student.zip"
    save_student(_ppo(), path)
    return path


@pytest.fixture(scope="module")
def foreign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same kind of student saved by plain SB3 (no description)."""
    path = tmp_path_factory.mktemp("foreign") / "foreign.zip"
    _ppo().save(path)
    return path


def _rewrite(src: Path, dst: Path, change: dict[str, bytes | None]) -> Path:
    """A copy of the zip ``src`` with members replaced (bytes), added, or dropped (None)."""
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for info in a.infolist():
            if info.filename not in change:
                b.writestr(info, a.read(info))
        for name, blob in change.items():
            if blob is not None:
                b.writestr(name, blob)
    return dst


def _evil_data(src: Path, marker: Path) -> bytes:
    """The zip's ``data`` with a pickle payload in clip_range's ':serialized:'."""
    with zipfile.ZipFile(src) as z:
        data = json.loads(z.read("data"))
    payload = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    data["clip_range"] = {":type:": "<class 'function'>", ":serialized:": payload}
    return json.dumps(data).encode()


def _description(path: Path) -> dict[str, Any]:
    with zipfile.ZipFile(path) as z:
        return json.loads(z.read(DESCRIPTION_MEMBER))


@pytest.mark.parametrize("name", ["student.zip", "student_attitude.zip"])
def test_shipped_students_load_safely_with_the_actions_of_ppo_load(name: str) -> None:
    from stable_baselines3 import PPO

    from cf_overtake.policies.history import stack_history

    path = ROOT / "agents" / name
    network, description = read_student(path)
    history = description.history_steps
    # random observations as one recorded sequence: each row's past is the rows before
    obs = stack_history(_random_observations(), history)
    expected, _ = PPO.load(path, device="cpu").predict(obs, deterministic=True)
    assert np.ptp(expected) > 0.5, "random observations should give varied actions"
    np.testing.assert_allclose(network.batch(obs), expected, atol=2e-5)
    np.testing.assert_allclose(np.array([network(o) for o in obs]), expected, atol=2e-5)
    assert description.control == ("attitude" if "attitude" in name else "rotor_speeds")
    assert description.inputs == {"observation_size": 26, "features": "canonical",
                                  "history_steps": history}  # fmt: skip
    assert network.history_steps == history


def test_an_evil_sb3_zip_is_refused_and_its_payload_never_runs(
    foreign: Path, tmp_path: Path
) -> None:
    marker = tmp_path / "pwned"
    evil = _rewrite(foreign, tmp_path / "evil.zip", {"data": _evil_data(foreign, marker)})
    with pytest.raises(StudentFileError, match=f"no {DESCRIPTION_MEMBER}.*trust-pickled-student"):
        load_policy(evil)
    assert not marker.exists()
    # The payload is real: the opt-in (PPO.load) runs it.
    with pytest.raises(Exception):  # noqa: B017 - SB3 then fails on the bogus clip_range
        load_policy(evil, trust_pickle=True)
    assert marker.exists()


def test_the_sb3_loader_refuses_without_the_explicit_opt_in(foreign: Path, tmp_path: Path) -> None:
    from cf_overtake.policies.student import load_student_sb3

    marker = tmp_path / "pwned"
    evil = _rewrite(foreign, tmp_path / "evil.zip", {"data": _evil_data(foreign, marker)})
    for flag in (False, 1, "yes"):
        with pytest.raises(PermissionError, match="trust_pickle=True"):
            load_student_sb3(evil, trust_pickle=flag)  # type: ignore[arg-type]
    with pytest.raises(PermissionError):
        load_student_sb3(evil)
    assert not marker.exists()


def test_a_payload_beside_a_valid_description_is_never_unpickled(
    student: Path, tmp_path: Path
) -> None:
    """The loader reads only the description and policy.pth: a pickle in ``data`` (which
    PPO.load would run) stays unread, and one in the weights is refused by torch."""
    marker = tmp_path / "pwned"
    evil = _rewrite(student, tmp_path / "evil.zip", {"data": _evil_data(student, marker)})
    policy = load_policy(evil, {"action_delay_steps": 1}, trust_pickle=True)
    assert isinstance(policy, StudentPolicy) and not marker.exists()

    buffer = io.BytesIO()
    with zipfile.ZipFile(student) as z:
        state = torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
    torch.save({**state, "log_std": _Payload(marker)}, buffer)
    evil_weights = _rewrite(student, tmp_path / "w.zip", {"policy.pth": buffer.getvalue()})
    with pytest.raises(StudentFileError, match="policy.pth is not a plain tensor state dict"):
        load_policy(evil_weights)
    assert not marker.exists()
    torch.load(io.BytesIO(buffer.getvalue()), weights_only=False)  # the payload is real
    assert marker.exists()


def _with_description(student: Path, dst: Path, **changes: Any) -> Path:
    desc = _description(student)
    for dotted, value in changes.items():
        section, _, key = dotted.partition("__")
        if key:
            desc[section][key] = value
        else:
            desc[section] = value
    return _rewrite(student, dst, {DESCRIPTION_MEMBER: json.dumps(desc).encode()})


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"actor__hidden_sizes": [16, 8]}, "shape"),
        ({"actor__hidden_sizes": [16]}, "weights do not match"),
        ({"inputs__features": "observation"}, "normalizer size 30 does not match"),
        ({"inputs__history_steps": 3}, "history_steps=3"),
        ({"inputs__features": "lidar"}, "features='lidar'"),
        ({"inputs__observation_size": 40}, "observation layout"),
        ({"format_version": 2}, "format_version 2 is newer"),
        ({"format": "other"}, "format is 'other'"),
        ({"actor__activation": "relu"}, "activation 'relu'"),
        ({"control": "thrust_vector"}, "control mode 'thrust_vector'"),
        ({"extra": 1}, r"unknown field\(s\) \['extra'\]"),
    ],
)
def test_a_description_that_does_not_fit_is_refused_naming_the_mismatch(
    student: Path, tmp_path: Path, changes: dict[str, Any], message: str
) -> None:
    bad = _with_description(student, tmp_path / "bad.zip", **changes)
    with pytest.raises(StudentFileError, match=message) as refused:
        load_policy(bad, trust_pickle=True)  # the opt-in does not bypass a bad description
    assert str(bad) in str(refused.value) and "\n" not in str(refused.value)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"payload.py": b"print('hi')"}, r"unexpected member\(s\) \['payload.py'\]"),
        ({"policy.pth": None}, "no policy.pth"),
        ({DESCRIPTION_MEMBER: b"{not json"}, "not valid JSON"),
        ({"policy.pth": b"garbage"}, "not a plain tensor state dict"),
    ],
)
def test_unexpected_content_is_refused(
    student: Path, tmp_path: Path, change: dict[str, bytes | None], message: str
) -> None:
    bad = _rewrite(student, tmp_path / "bad.zip", change)
    with pytest.raises(StudentFileError, match=message):
        load_policy(bad)


def test_weights_of_another_dtype_or_non_finite_are_refused(student: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(student) as z:
        state = torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
    for name, tensors, message in (
        ("f64.zip", {**state, "log_std": state["log_std"].double()}, "not dense float32"),
        ("nan.zip", {**state, "action_net.bias": state["action_net.bias"] * np.nan}, "non-finite"),
        ("extra.zip", {**state, "backdoor": torch.zeros(3)}, r"unexpected \['backdoor'\]"),
    ):
        buffer = io.BytesIO()
        torch.save(tensors, buffer)
        bad = _rewrite(student, tmp_path / name, {"policy.pth": buffer.getvalue()})
        with pytest.raises(StudentFileError, match=message):
            read_student(bad)


def test_the_opt_in_loads_a_plain_sb3_zip_and_add_description_converts_it(
    foreign: Path, tmp_path: Path
) -> None:
    from stable_baselines3 import PPO

    obs = _random_observations(100)
    expected, _ = PPO.load(foreign, device="cpu").predict(obs, deterministic=True)
    trusted = load_policy(foreign, {"action_delay_steps": 1}, trust_pickle=True)
    assert isinstance(trusted, StudentPolicy)
    np.testing.assert_allclose(trusted.network.batch(obs), expected, atol=2e-5)
    assert trusted.meta["env_options"] == {"action_delay_steps": 1}

    converted = tmp_path / "converted.zip"
    converted.write_bytes(foreign.read_bytes())
    add_description(converted)
    safe = load_policy(converted, {"action_delay_steps": 1})
    np.testing.assert_array_equal(safe.network.batch(obs), trusted.network.batch(obs))
    assert read_description(converted).env_options == {"action_delay_steps": 1}
    with zipfile.ZipFile(foreign) as a, zipfile.ZipFile(converted) as b:
        assert all(a.read(n) == b.read(n) for n in a.namelist())  # the SB3 members unchanged
    PPO.load(converted, device="cpu")  # still an SB3 zip


def test_trust_pickle_must_be_a_bool(student: Path) -> None:
    from cf_overtake.mpc.config import SettingsError

    with pytest.raises(SettingsError, match="trust_pickle"):
        load_policy(student, trust_pickle="yes")


def test_evaluate_cli_refuses_an_evil_zip_in_one_line_and_runs_nothing(
    foreign: Path, tmp_path: Path, load_script, capsys: pytest.CaptureFixture[str]
) -> None:
    marker = tmp_path / "pwned"
    evil = _rewrite(foreign, tmp_path / "evil.zip", {"data": _evil_data(foreign, marker)})
    code = load_script("evaluate").main(
        ["--policy", str(evil), "--episodes", "1", "--workers", "1", "--quiet"]
    )
    err = capsys.readouterr().err
    assert code == 2 and "--trust-pickled-student" in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not marker.exists()


def test_fly_refuses_an_evil_zip_unless_trusted_and_runs_nothing(
    foreign: Path, tmp_path: Path, load_script, capsys: pytest.CaptureFixture[str]
) -> None:
    from cf_overtake.hardware import app
    from cf_overtake.hardware.fly_args import FlyArgs

    fly = load_script("fly")
    assert fly.parse_args(["--sim", "--trust-pickled-student"]).trust_pickled_student
    assert not fly.parse_args(["--sim"]).trust_pickled_student
    marker = tmp_path / "pwned"
    evil = _rewrite(foreign, tmp_path / "evil.zip", {"data": _evil_data(foreign, marker)})
    assert app.main(FlyArgs(sim=True, fast=True, live=False, policy=str(evil))) == 2
    err = capsys.readouterr().err
    assert "--trust-pickled-student" in err and "Traceback" not in err, err
    assert not marker.exists()
