"""The host build of the exported C against the torch and NumPy students.

:func:`compare_host` feeds the C, episode by episode and in order (its history ring
sees what the student's did), the observations of held-out episodes and returns the
largest differences:

- ``observation``: ``cfo_build_observation`` of the state, target and obstacle the
  observation encodes, against the observation;
- ``features``: the network's input before normalisation (canonical features and
  history), against torch's and NumPy's;
- ``actions``: against the torch student and the NumPy student;
- ``setpoint``: ``cfo_action_to_setpoint`` of the torch action against
  :func:`cf_overtake.hardware.conversions.attitude_to_setpoint` of
  :func:`cf_overtake.envs.actions.action_to_attitude` of it (thrust commands that
  differ are counted; the angles are compared as float32).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cf_overtake.onboard.host import HostPolicy
from cf_overtake.onboard.model import OnboardModel
from cf_overtake.onboard.reference import torch_student

__all__ = ["compare_host", "TOLERANCE"]

TOLERANCE = 1e-5
"""The agreement the export must reach (features and actions, absolute)."""


def _c_observation(policy: HostPolicy, obs: np.ndarray) -> np.ndarray:
    from cf_overtake.envs.observation import body_to_world, split_observation

    parts = split_observation(obs)
    state = parts["ego_state"]
    q = state[3:7]
    v_world = body_to_world(q, state[7:10])
    return policy.observation(state[0:3], q, v_world, state[10:13], parts["target"],
                              parts["obstacle_pos"], parts["obstacle_vel"],
                              parts["prev_action"])  # fmt: skip


def compare_host(
    model: OnboardModel, policy: HostPolicy, episodes: list[np.ndarray]
) -> dict[str, Any]:
    """The largest differences (absolute) between the C and the references on
    ``episodes`` (each (T, 26), in time order), and whether they meet :data:`TOLERANCE`.
    """
    from cf_overtake.envs.actions import action_to_attitude
    from cf_overtake.hardware.conversions import attitude_to_setpoint
    from cf_overtake.policies.history import ObservationHistory, stack_history
    from cf_overtake.policies.student import StudentNetwork

    reference = torch_student(model)
    numpy_student = StudentNetwork.from_layers(
        list(model.weights), list(model.biases), model.mean, model.inv_std,
        model.features, model.history_steps,
    )  # fmt: skip
    worst = {k: 0.0 for k in ("observation", "features_torch", "features_numpy",
                              "actions_torch", "actions_numpy", "setpoint_deg")}  # fmt: skip
    thrust_mismatches, n = 0, 0
    for episode in episodes:
        extended = stack_history(episode, model.history_steps)
        t_features, t_actions = reference(extended)
        policy.reset()
        memory = ObservationHistory(model.history_steps)
        for obs, t_feat, t_act in zip(episode, t_features, t_actions, strict=True):
            x = memory.push(obs)
            c_input = policy.policy_input(obs)
            c_action = policy.forward(c_input)
            n_feat = numpy_student._features(x)
            n_action = numpy_student(x)
            c_obs = _c_observation(policy, obs)
            worst["observation"] = max(worst["observation"], float(np.max(np.abs(c_obs - obs))))
            worst["features_torch"] = max(worst["features_torch"],
                                          float(np.max(np.abs(c_input - t_feat))))  # fmt: skip
            worst["features_numpy"] = max(worst["features_numpy"],
                                          float(np.max(np.abs(c_input - n_feat))))  # fmt: skip
            worst["actions_torch"] = max(worst["actions_torch"],
                                         float(np.max(np.abs(c_action - t_act))))  # fmt: skip
            worst["actions_numpy"] = max(worst["actions_numpy"],
                                         float(np.max(np.abs(c_action - n_action))))  # fmt: skip
            c_sp = policy.setpoint(t_act)
            cmd = action_to_attitude(t_act, model.params)
            py_sp = attitude_to_setpoint(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rate_radps,
                                         cmd.thrust_n, model.firmware).as_args()  # fmt: skip
            deg = np.abs(np.asarray(c_sp[:3], np.float32) - np.asarray(py_sp[:3], np.float32))
            worst["setpoint_deg"] = max(worst["setpoint_deg"], float(deg.max()))
            thrust_mismatches += int(c_sp[3] != py_sp[3])
            n += 1
    return {
        "observations": n,
        "episodes": len(episodes),
        "max_abs_difference": worst,
        "thrust_command_mismatches": thrust_mismatches,
        "tolerance": TOLERANCE,
        "within_tolerance": bool(
            max(v for k, v in worst.items() if k != "setpoint_deg") <= TOLERANCE
            and worst["setpoint_deg"] == 0.0
            and thrust_mismatches == 0
        ),
    }
