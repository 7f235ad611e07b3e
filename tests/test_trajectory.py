"""Uploaded trajectories: the poly4d layout (against cflib's own packing), the obstacle's
path as pieces, and the simulated high-level commander flying them as the firmware's
planner does (``define_trajectory``, ``start_trajectory``, ``piecewise_eval``), fed
the packets cflib's ``HighLevelCommander`` sends."""

from __future__ import annotations

import errno
from unittest.mock import MagicMock

import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.high_level_commander import HighLevelCommander as CflibCommander
from cflib.crazyflie.mem import Poly4D

from cf_overtake.envs.scenarios import make_scenario
from cf_overtake.hardware.sim_high_level import (
    HighLevelCommander,
    PlannerState,
    decode_trajectory_command,
)
from cf_overtake.hardware.trajectory import (
    MAX_START_ACCEL_MPS2,
    POLY4D_BYTES,
    START_BLEND_S,
    TrajectoryPiece,
    TrajectoryUploadError,
    evaluate_pieces,
    obstacle_path_pieces,
    pack_pieces,
    unpack_pieces,
)
from cf_overtake.hardware.trajectory_memory import MEM_TYPE_TRAJ, TrajectoryMemoryPort

RNG = np.random.default_rng(3)
SCENARIOS = [make_scenario("overtake"), make_scenario("crossing")] + [
    s
    for s in (make_scenario("mixed", np.random.default_rng(seed)) for seed in range(8))
    if s.obstacle_duration_s > 0
]


def _random_piece() -> TrajectoryPiece:
    return TrajectoryPiece(float(RNG.uniform(0.2, 2.0)), RNG.normal(0.0, 0.3, (3, 8)))


def test_a_piece_packs_as_cflibs_poly4d_and_back() -> None:
    piece = _random_piece()
    theirs = Poly4D(
        piece.duration_s,
        *(Poly4D.Poly(list(map(float, axis))) for axis in piece.coefficients),
        Poly4D.Poly([0.0] * 8),
    ).pack()
    assert piece.pack() == bytes(theirs) and len(theirs) == POLY4D_BYTES
    back = TrajectoryPiece.unpack(theirs)
    np.testing.assert_allclose(back.coefficients, piece.coefficients, rtol=1e-6, atol=1e-7)
    assert back.duration_s == pytest.approx(piece.duration_s, rel=1e-6)


def test_more_pieces_than_the_memory_holds_are_refused() -> None:
    with pytest.raises(TrajectoryUploadError, match="holds 4096"):
        pack_pieces([_random_piece() for _ in range(32)])


def _samples(pieces, t_end_s: float, n: int = 1500):
    ts = np.linspace(0.0, t_end_s, n)
    return ts, [evaluate_pieces(pieces, t) for t in ts]


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda s: s.name)
def test_the_uploaded_path_starts_at_rest_meets_the_plan_and_ends_at_rest(scenario) -> None:
    pieces = obstacle_path_pieces(scenario)
    start = np.asarray(scenario.obstacle_start_m)
    p0, v0, a0 = evaluate_pieces(pieces, 0.0)
    np.testing.assert_allclose(p0, start, atol=1e-9)
    assert np.abs(v0).max() < 1e-9 and np.abs(a0).max() < 1e-9  # as it hovers there
    joins = np.cumsum([piece.duration_s for piece in pieces])[:-1]
    for t in joins:  # continuous position, velocity and acceleration at every join
        before = evaluate_pieces(pieces, t - 1e-7)
        after = evaluate_pieces(pieces, t + 1e-7)
        for x, y in zip(before, after, strict=True):
            np.testing.assert_allclose(x, y, atol=1e-5)
    first, last = pieces[0].duration_s, pieces[-2].duration_s
    speed = float(np.linalg.norm(scenario.obstacle_velocity_mps))
    ts, states = _samples(pieces, sum(piece.duration_s for piece in pieces) + 1.0)
    off_plan = np.array(
        [
            np.linalg.norm(s[0] - scenario.obstacle_state(t)[0])
            for t, s in zip(ts, states, strict=True)
        ]
    )
    # behind by the start's catch-up at most, or the corner's cut:
    assert off_plan.max() <= max(0.227 * speed * first, 0.079 * speed * last) + 1e-9
    on_plan = (ts >= first) & (ts <= scenario.obstacle_duration_s - last / 2)
    assert off_plan[on_plan].max() < 1e-9 if on_plan.any() else True  # the plan itself
    end = np.asarray(scenario.obstacle_end_m)
    p, v, _ = states[-1]
    np.testing.assert_allclose(p, end, atol=1e-9)
    assert np.abs(v).max() == 0.0


def test_a_faster_obstacle_starts_over_a_longer_blend_within_the_acceleration() -> None:
    base = make_scenario("overtake")
    v = np.asarray(base.obstacle_velocity_mps)
    fast = base.with_overrides(obstacle_velocity_mps=tuple(3 * v), obstacle_duration_s=2.5)
    pieces = obstacle_path_pieces(fast)
    assert pieces[0].duration_s > START_BLEND_S
    ts, states = _samples(pieces[:1], pieces[0].duration_s)
    assert max(np.linalg.norm(s[2]) for s in states) <= MAX_START_ACCEL_MPS2


def test_a_static_obstacle_has_no_path_to_upload() -> None:
    assert obstacle_path_pieces(make_scenario("seed")) == []


# --------------------------------------------------------------------------- firmware side
def _cflib_packets() -> tuple[CflibCommander, list[bytes]]:
    """cflib's own high-level commander, its packets captured (protocol version 12)."""
    cf = MagicMock(spec=Crazyflie)
    cf.platform = MagicMock()  # an instance attribute: not in the class's spec
    cf.platform.get_protocol_version.return_value = 12
    sent: list[bytes] = []
    cf.send_packet.side_effect = lambda pk: sent.append(bytes(pk.data))
    return CflibCommander(cf), sent


def _commander_with(pieces, trajectory_id: int = 1) -> HighLevelCommander:
    commander = HighLevelCommander()
    port = TrajectoryMemoryPort(commander)
    data = pack_pieces(pieces)
    for offset in range(0, len(data), 24):  # as cflib writes it: 24 bytes a packet
        header = bytes([0]) + offset.to_bytes(4, "little")
        (answer,) = port.handle(2, header + data[offset : offset + 24])
        assert answer == (2, header + bytes([0]))
    cflib, sent = _cflib_packets()
    cflib.define_trajectory(trajectory_id, 0, len(pieces))
    message = decode_trajectory_command(sent[-1])
    assert message == ("define_trajectory", trajectory_id, 1, 0, 0, len(pieces))
    assert commander.define_trajectory(*message[1:]) == 0
    return commander


def _start(commander: HighLevelCommander, t_s: float, *args, **kwargs) -> int:
    cflib, sent = _cflib_packets()
    cflib.start_trajectory(*args, **kwargs)
    message = decode_trajectory_command(sent[-1])
    assert message is not None and message[0] == "start_trajectory"
    return commander.start_trajectory(t_s, *message[1:])


def test_the_memory_port_answers_cflibs_questions_about_its_one_memory() -> None:
    port = TrajectoryMemoryPort(HighLevelCommander())
    assert port.handle(0, bytes([1])) == [(0, bytes([1, 1]))]
    ((channel, details),) = port.handle(0, bytes([2, 0]))
    assert channel == 0 and details[2] == MEM_TYPE_TRAJ
    assert int.from_bytes(details[3:7], "little") == 4096 and len(details) == 15
    ((_, refused),) = port.handle(2, bytes([0]) + (4090).to_bytes(4, "little") + bytes(24))
    assert refused[5] == errno.EIO  # past the memory's end: nothing written
    ((_, read),) = port.handle(1, bytes([0]) + (0).to_bytes(4, "little") + bytes([8]))
    assert read[5] == 0 and read[6:] == bytes(8)


def test_the_planner_flies_the_uploaded_pieces_as_piecewise_eval() -> None:
    scenario = make_scenario("crossing")
    pieces = obstacle_path_pieces(scenario)
    commander = _commander_with(pieces)
    assert _start(commander, 10.0, 1) == 0
    assert commander.state == PlannerState.FLYING
    total = sum(piece.duration_s for piece in pieces)
    for t in np.linspace(0.0, total + 2.0, 97):
        got = commander.goal(10.0 + t)
        want = evaluate_pieces(unpack_pieces(pack_pieces(pieces), 0, len(pieces)), t)
        for x, y in zip(got, want, strict=True):
            np.testing.assert_allclose(x, y, atol=1e-9)
    assert commander.state == PlannerState.FLYING  # past its end: holds the end point
    np.testing.assert_allclose(
        commander.goal(10.0 + total + 5)[0], scenario.obstacle_end_m, atol=1e-5
    )


def test_time_scale_relative_and_reversed_as_the_firmware_does() -> None:
    pieces = obstacle_path_pieces(make_scenario("overtake"))
    total = sum(piece.duration_s for piece in pieces)
    slow = _commander_with(pieces)
    _start(slow, 0.0, 1, time_scale=2.0)
    p, v, _ = slow.goal(3.0)
    p1, v1, _ = evaluate_pieces(pieces, 1.5)
    np.testing.assert_allclose(p, p1, atol=1e-5)
    np.testing.assert_allclose(v, v1 / 2.0, atol=1e-5)
    shifted = _commander_with(pieces)
    shifted.tell_state(np.array([0.1, 0.2, 0.3]), np.zeros(3))  # where it is, idle
    _start(shifted, 0.0, 1, relative_position=True)
    np.testing.assert_allclose(shifted.goal(0.0)[0], [0.1, 0.2, 0.3], atol=1e-5)
    back = _commander_with(pieces)
    _start(back, 0.0, 1, reversed=True)
    np.testing.assert_allclose(back.goal(0.0)[0], evaluate_pieces(pieces, total)[0], atol=1e-5)
    np.testing.assert_allclose(
        back.goal(total - 0.5)[1], -evaluate_pieces(pieces, 0.5)[1], atol=1e-5
    )
    np.testing.assert_allclose(back.goal(total + 1.0)[0], pieces[0].evaluate(0.0)[0], atol=1e-5)


def test_an_undefined_trajectory_changes_nothing_a_compressed_one_is_refused() -> None:
    commander = _commander_with(obstacle_path_pieces(make_scenario("overtake")))
    assert _start(commander, 0.0, 7) == 0 and commander.state == PlannerState.IDLE
    assert commander.define_trajectory(2, 1, 1, 0, 2) == 0  # type 1: compressed
    assert _start(commander, 0.0, 2) == errno.ENOEXEC and commander.state == PlannerState.IDLE
    assert commander.define_trajectory(31, 1, 0, 0, 1) == errno.ENOEXEC


def test_a_go_to_during_a_trajectory_starts_where_the_trajectory_is() -> None:
    pieces = obstacle_path_pieces(make_scenario("crossing"))
    commander = _commander_with(pieces)
    _start(commander, 0.0, 1)
    here, velocity, _ = commander.goal(2.0)
    commander.go_to(2.0, here + 0.1, 1.0)
    p, v, _ = commander.goal(2.0)
    np.testing.assert_allclose(p, here, atol=1e-9)
    np.testing.assert_allclose(v, velocity, atol=1e-9)  # smoothly on from its velocity
