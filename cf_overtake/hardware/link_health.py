"""Link health from what arrives: packet loss from the gaps in a periodic log stream.

The firmware stamps every log packet with its own clock (ms). A stream logged every
``period_ms`` that jumps by ``k`` periods lost ``k - 1`` packets on the way, whatever
the radio's retries did; a resent packet that got through is not lost.
"""

from __future__ import annotations

from collections import deque

__all__ = ["StreamLossMeter", "LOSS_WINDOW", "retries_from_link_quality"]

LOSS_WINDOW = 100
"""Expected packets the loss fraction is taken over (2 s at 50 Hz)."""


def retries_from_link_quality(quality_percent: float) -> float:
    """Mean radio retries per packet of cflib's link quality (``100 - 10 x retries``)."""
    return max(0.0, (100.0 - float(quality_percent)) / 10.0)


class StreamLossMeter:
    """Counts the packets missing from a periodic stream by their timestamps.

    :param period_ms: the stream's period (ms).
    :param window: expected packets the fraction is taken over (-).
    """

    def __init__(self, period_ms: float, window: int = LOSS_WINDOW) -> None:
        self.period_ms = float(period_ms)
        self._window = window
        self._last_ms: float | None = None
        self._slots: deque[bool] = deque(maxlen=window)  # True = lost
        self.received = 0
        self.lost = 0

    def add(self, timestamp_ms: float) -> None:
        """One packet arrived, stamped ``timestamp_ms`` by the sender (ms)."""
        self.received += 1
        if self._last_ms is not None:
            periods = round((float(timestamp_ms) - self._last_ms) / self.period_ms)
            if periods <= 0:  # duplicate or reordered: not a gap
                return
            missing = min(periods - 1, self._window)
            self.lost += missing
            self._slots.extend([True] * missing)
        self._last_ms = float(timestamp_ms)
        self._slots.append(False)

    @property
    def loss(self) -> float:
        """Fraction of the last ``window`` expected packets that did not arrive (nan
        before the second packet)."""
        if self.received < 2:
            return float("nan")
        return sum(self._slots) / len(self._slots)
