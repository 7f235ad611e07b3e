"""The exported C equals the students it came from (host build with gcc, via ctypes).

Pinned: the shipped student's canonical features, network inputs and actions agree with
the torch and NumPy students to 1e-5 on held-out mixed episodes; a student with
remembered steps agrees step by step (the C ring buffer = ObservationHistory); the map
to send_setpoint is conversions.py's to the thrust command's integer; the C's own tanh;
the refusals (rotor-speed student, unexpected inputs). Skipped without gcc (the export
itself is tested either way).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from cf_overtake.envs.actions import action_to_attitude
from cf_overtake.hardware.conversions import attitude_to_setpoint
from cf_overtake.onboard import OnboardExportError, OnboardModel, export_c, load_onboard_model
from cf_overtake.onboard.compare import TOLERANCE, compare_host
from cf_overtake.onboard.host import HostPolicy, build_host_library, find_compiler
from cf_overtake.onboard.reference import held_out_episodes
from cf_overtake.params import DEFAULT_PARAMS, FirmwareParams
from cf_overtake.policies.student_file import DESCRIPTION_MEMBER

SHIPPED = REPO / "agents" / "student_attitude.zip"
ROTOR_STUDENT = REPO / "agents" / "student.zip"
N_OBSERVATIONS = 400
"""Held-out observations of the suite's check (the 10,000 of docs/onboard.md: the script)."""

needs_gcc = pytest.mark.skipif(
    find_compiler("gcc") is None,
    reason="gcc is not installed (apt-get install gcc): the host build of the exported C "
    "cannot be compared with the student",
)


@pytest.fixture(scope="module")
def shipped_model() -> OnboardModel:
    return load_onboard_model(SHIPPED)


@pytest.fixture(scope="module")
def episodes() -> list[np.ndarray]:
    return held_out_episodes(SHIPPED, N_OBSERVATIONS)


@pytest.fixture(scope="module")
def shipped_c(shipped_model: OnboardModel, tmp_path_factory: pytest.TempPathFactory) -> HostPolicy:
    if find_compiler("gcc") is None:
        pytest.skip("gcc is not installed (apt-get install gcc)")
    src = tmp_path_factory.mktemp("shipped")
    export_c(shipped_model, src)
    return HostPolicy(build_host_library(src), shipped_model.input_size)


def _random_model(features: str, history_steps: int, seed: int = 0, **kw: object) -> OnboardModel:
    """A small random student (the C does not care what the weights learnt)."""
    from cf_overtake.policies.student import FEATURE_SIZES

    rng = np.random.default_rng(seed)
    n_in = FEATURE_SIZES[features] + 10 * history_steps
    sizes = [n_in, 24, 17, 4]  # odd widths: the unrolled loop's remainder runs
    pairs = zip(sizes[:-1], sizes[1:], strict=True)
    weights = [rng.normal(0, 1 / np.sqrt(a), (b, a)) for a, b in pairs]
    biases = [rng.normal(0, 0.1, b) for b in sizes[1:]]
    return OnboardModel(tuple(weights), tuple(biases), rng.normal(0, 0.3, n_in),
                        rng.uniform(0.5, 3.0, n_in), features, history_steps, **kw)  # fmt: skip


def _build(model: OnboardModel, folder: Path) -> HostPolicy:
    export_c(model, folder)
    return HostPolicy(build_host_library(folder), model.input_size)


@needs_gcc
def test_shipped_student_c_equals_torch_and_numpy_on_held_out_episodes(
    shipped_model: OnboardModel, shipped_c: HostPolicy, episodes: list[np.ndarray]
) -> None:
    result = compare_host(shipped_model, shipped_c, episodes)
    assert result["observations"] == N_OBSERVATIONS
    worst = result["max_abs_difference"]
    assert worst["features_torch"] <= TOLERANCE and worst["features_numpy"] <= TOLERANCE
    assert worst["actions_torch"] <= TOLERANCE and worst["actions_numpy"] <= TOLERANCE
    assert worst["observation"] <= TOLERANCE
    assert result["thrust_command_mismatches"] == 0 and worst["setpoint_deg"] == 0.0
    assert result["within_tolerance"]


@needs_gcc
@pytest.mark.parametrize(("features", "history_steps"), [("canonical", 3), ("observation", 2)])
def test_history_student_ring_buffer_equals_observation_history(
    features: str, history_steps: int, episodes: list[np.ndarray], tmp_path: Path
) -> None:
    model = _random_model(features, history_steps)
    c = _build(model, tmp_path)
    result = compare_host(model, c, episodes[:2])  # two episodes: reset() between them
    assert result["episodes"] == 2
    assert result["within_tolerance"], result["max_abs_difference"]


@needs_gcc
@pytest.mark.parametrize(
    "firmware", [FirmwareParams(), FirmwareParams(motor_thrust_max_n=0.1, thrust_cmd_clip=50000)]
)
def test_setpoint_map_is_conversions_to_the_thrust_integer(
    firmware: FirmwareParams, tmp_path: Path
) -> None:
    """The C map's constants are generated: another firmware gives its own commands."""
    c = _build(_random_model("canonical", 0, firmware=firmware), tmp_path)
    rng = np.random.default_rng(1)
    actions = np.concatenate([
        rng.uniform(-1, 1, (1000, 4)),
        np.array([[-1, -1, -1, -1], [1, 1, 1, 1], [0, 0, 0, 0], [0.3, -0.7, 0.9, -0.1]]),
    ]).astype(np.float32)  # fmt: skip
    for a in actions:
        cmd = action_to_attitude(a, DEFAULT_PARAMS)
        expected = attitude_to_setpoint(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rate_radps,
                                        cmd.thrust_n, firmware).as_args()  # fmt: skip
        got = c.setpoint(a)
        assert got[3] == expected[3]
        np.testing.assert_array_equal(np.float32(got[:3]), np.float32(expected[:3]))
    assert c.setpoint(np.ones(4, np.float32))[3] == firmware.thrust_cmd_clip
    assert c.setpoint(-np.ones(4, np.float32))[3] == 0


@needs_gcc
def test_c_tanh_within_2e7_of_tanh(shipped_c: HostPolicy) -> None:
    xs = np.concatenate([np.linspace(-12, 12, 20001), [0.0, 0.25, -0.25, 9.0, 1e-8, 80.0]])
    err = max(abs(shipped_c.tanh(x) - np.tanh(np.float64(np.float32(x)))) for x in xs)
    assert err < 2e-7


@needs_gcc
def test_c_refuses_non_finite_observation(shipped_c: HostPolicy) -> None:
    obs = np.zeros(26, np.float32)
    obs[6] = 1.0
    obs[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        shipped_c.act(obs)


def test_rotor_speed_student_refused_in_one_line() -> None:
    with pytest.raises(OnboardExportError, match="'rotor_speeds' student") as info:
        load_onboard_model(ROTOR_STUDENT)
    assert "\n" not in str(info.value)


def test_student_with_unexpected_inputs_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(SHIPPED) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == DESCRIPTION_MEMBER:
                description = json.loads(data)
                description["inputs"]["observation_size"] = 32
                data = json.dumps(description).encode()
            dst.writestr(item, data)
    with pytest.raises(OnboardExportError, match="observations of 32 entries") as info:
        load_onboard_model(bad)
    assert "\n" not in str(info.value)


def test_export_script_writes_the_sources_from_package_constants(
    load_script: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cf_overtake.envs.observation import OBS_SIZE
    from cf_overtake.params import DEFAULT_FIRMWARE

    script = load_script("export_onboard")  # type: ignore[operator]
    assert script.main(["--student", str(SHIPPED), "--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["cfo_model.c", "cfo_model.h", "cfo_policy.c", "cfo_policy.h"]
    header = (tmp_path / "cfo_model.h").read_text()
    assert f"#define CFO_OBS_SIZE {OBS_SIZE}\n" in header
    assert f"#define CFO_THRUST_CMD_CLIP {DEFAULT_FIRMWARE.thrust_cmd_clip}\n" in header
    assert "const float" in (tmp_path / "cfo_model.c").read_text()
    assert script.main(["--student", str(ROTOR_STUDENT), "--out", str(tmp_path)]) == 2
    assert "error:" in capsys.readouterr().err
