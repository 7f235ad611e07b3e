"""Link health: packet loss from the gaps of a periodic stream, retries apart."""

from __future__ import annotations

import math

import pytest

from cf_overtake.hardware.link_health import StreamLossMeter, retries_from_link_quality


def test_no_gaps_is_no_loss_and_one_packet_is_unknown() -> None:
    meter = StreamLossMeter(20)
    meter.add(0)
    assert math.isnan(meter.loss)
    for k in range(1, 50):
        meter.add(20 * k)
    assert meter.loss == 0.0 and meter.lost == 0


def test_a_jump_of_k_periods_is_k_minus_1_lost_and_jitter_is_not() -> None:
    meter = StreamLossMeter(20, window=100)
    for t in (0, 21, 39, 100, 120):  # 39 -> 100: 60 ms = 3 periods, 2 lost
        meter.add(t)
    assert meter.lost == 2
    assert meter.loss == pytest.approx(2 / 7)  # 5 received + 2 lost expected


def test_loss_is_over_the_recent_window() -> None:
    meter = StreamLossMeter(20, window=10)
    meter.add(0)
    meter.add(100)  # 4 lost
    for k in range(6, 20):
        meter.add(20 * k)
    assert meter.lost == 4 and meter.loss == 0.0


def test_link_quality_is_retries_not_loss() -> None:
    # cflib: quality = 100 - 10 x mean retries; it never says a packet was lost.
    assert retries_from_link_quality(100.0) == 0.0
    assert retries_from_link_quality(70.0) == pytest.approx(3.0)
