"""The attitude OCP's cost on the change of the first control from the one in flight
(``attitude_change_r_diag``): both back-ends solve the same NLP with it, it pulls the
first control toward the one in flight and nothing else, and bad weights are refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cf_overtake.mpc.config import MPCConfig, SettingsError
from cf_overtake.mpc.controller import MPC

S = (6000.0, 6000.0, 0.0, 0.0)
START = np.zeros(9)
START[2] = 1.0
TARGET = np.array([1.2, 0.4, 1.0])
FAR_OBSTACLE = np.array([-1.4, -1.4, 0.3])


def _mpc(solver: str, change: tuple[float, ...] = S) -> MPC:
    cfg = MPCConfig(model="attitude", solver=solver, attitude_change_r_diag=change)
    return MPC(cfg)


def _tilt(u0: np.ndarray) -> float:
    return math.hypot(u0[0], u0[1])


def test_rti_and_ipopt_agree_on_the_first_control_with_the_change_cost() -> None:
    hover = _mpc("ipopt").problem.to_physical(np.zeros(4))
    ipopt = _mpc("ipopt").solve(START, TARGET, FAR_OBSTACLE, previous_control=hover)
    rti = _mpc("acados-rti").solve(START, TARGET, FAR_OBSTACLE, previous_control=hover)
    assert ipopt.status.value == "ok" and rti.status.value == "ok"
    np.testing.assert_allclose(rti.u0, ipopt.u0, atol=2e-3)


def test_the_change_cost_limits_the_first_tilt_from_hover_and_follows_the_control_in_flight() -> (
    None
):
    free = _mpc("acados-rti", (0.0, 0.0, 0.0, 0.0)).solve(START, TARGET, FAR_OBSTACLE)
    limited = _mpc("acados-rti").solve(START, TARGET, FAR_OBSTACLE)  # None: from hover
    assert _tilt(free.u0) > math.radians(10.0)  # the report's OCP jumps towards the bound
    assert _tilt(limited.u0) < 0.5 * _tilt(free.u0)
    # in flight at the free plan's first control: the change cost no longer holds it back
    mpc = _mpc("acados-rti")
    following = mpc.solve(START, TARGET, FAR_OBSTACLE, previous_control=free.u0)
    assert _tilt(following.u0) > 0.8 * _tilt(free.u0)
    # the later controls of the plan are not constrained by it: the plan reaches the tilt
    assert np.max(np.hypot(limited.controls[:, 0], limited.controls[:, 1])) > _tilt(limited.u0)


def test_zero_change_weights_leave_the_report_ocp_as_it_was() -> None:
    a = _mpc("acados-rti", (0.0, 0.0, 0.0, 0.0))
    b = _mpc("acados-rti", (0.0, 0.0, 0.0, 0.0))
    tilted = a.problem.to_physical(np.array([0.2, -0.2, 0.0, 0.1]))
    np.testing.assert_array_equal(
        a.solve(START, TARGET, FAR_OBSTACLE).u0,
        b.solve(START, TARGET, FAR_OBSTACLE, previous_control=tilted).u0,
    )


@pytest.mark.parametrize(
    "bad", [(1.0, 1.0, 1.0), (-1.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 0.0), (math.inf,) * 4]
)
def test_bad_change_weights_are_refused_naming_the_setting(bad: tuple[float, ...]) -> None:
    with pytest.raises(ValueError, match="attitude_change_r_diag"):
        MPCConfig(model="attitude", attitude_change_r_diag=bad)
    with pytest.raises(SettingsError, match="attitude_change_r_diag"):
        MPCConfig.from_dict({"attitude_change_r_diag": list(bad)})


def test_a_non_finite_control_in_flight_is_refused() -> None:
    mpc = _mpc("acados-rti")
    with pytest.raises(ValueError, match="previous_control"):
        mpc.solve(START, TARGET, FAR_OBSTACLE, previous_control=np.array([np.nan, 0, 0, 0.3]))
