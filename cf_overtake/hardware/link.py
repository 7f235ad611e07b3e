"""The one small interface between the flight and a Crazyflie, real or simulated.

A :class:`Link` gives the latest state estimate with the time it arrived, the battery
voltage and the link's health, and sends the low-level commands of cflib's commander:
arm, an attitude setpoint, and the stop sequence. Take-off, the policy and landing are
phases of :mod:`cf_overtake.hardware.flight` built on these calls, so they run the very
same code on the radio and in the simulator.

All times are on the link's own clock :meth:`Link.now` (s): monotonic wall time on
the radio, simulated time in the simulator's ``--fast`` mode.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Protocol, runtime_checkable

import numpy as np

from cf_overtake.hardware.conversions import AttitudeSetpoint

__all__ = [
    "Link",
    "LinkError",
    "NoRadioError",
    "LinkConnectionError",
    "ArmingRefusedError",
    "SimulationUnstableError",
    "SupervisorState",
    "StateEstimate",
    "LinkStats",
    "HighLevelCommander",
]


class LinkError(RuntimeError):
    """Anything that keeps the link from working; its message says what to do."""


class NoRadioError(LinkError):
    """No Crazyradio (or no Crazyflie answering) was found."""


class LinkConnectionError(LinkError):
    """Connecting failed or timed out, or the connection was lost."""


class ArmingRefusedError(LinkError):
    """The Crazyflie's supervisor will not (or did not) arm; the message says why."""


class SimulationUnstableError(RuntimeError):
    """The simulated drone's physics diverged (MuJoCo: NaN, Inf or huge values): what
    it flew is void, and the flight counts as failed (not a link error: the link
    worked)."""


@dataclass(frozen=True)
class SupervisorState:
    """The firmware supervisor's state bitfield (``cf.supervisor.read_bitfield()``).

    Bits, as ``supervisor.c`` packs them: 0 can be armed, 1 armed, 2 auto-armed,
    3 can fly, 4 flying, 5 tumbled, 6 locked, 7 crashed.
    """

    bitfield: int

    def bit(self, index: int) -> bool:
        """Bit ``index`` of the bitfield."""
        return bool((self.bitfield >> index) & 1)

    can_be_armed = property(lambda self: self.bit(0))
    is_armed = property(lambda self: self.bit(1))
    is_auto_armed = property(lambda self: self.bit(2))
    can_fly = property(lambda self: self.bit(3))
    is_flying = property(lambda self: self.bit(4))
    is_tumbled = property(lambda self: self.bit(5))
    is_locked = property(lambda self: self.bit(6))
    is_crashed = property(lambda self: self.bit(7))

    def refusal_before_arming(self) -> str:
        """Why the drone must not be armed now, or "" if it may."""
        if self.is_locked:
            return (
                "the Crazyflie's supervisor is locked (after an emergency stop, a "
                "watchdog timeout or a crash): restart the Crazyflie (power off and on)"
            )
        if self.is_crashed:
            return "the Crazyflie reports a crash: put it on its feet and restart it"
        if self.is_tumbled:
            return "the Crazyflie is tumbled (upside down or on its side): put it level"
        if self.is_flying:
            return "the Crazyflie says it is already flying: land it first"
        if not (self.can_be_armed or self.is_armed or self.is_auto_armed):
            return (
                "the Crazyflie's supervisor cannot be armed (bitfield "
                f"0x{self.bitfield:04X}): is it charging or on USB power, are its sensors "
                "still calibrating (keep it still), or did it not answer?"
            )
        return ""

    def refusal_after_arming(self) -> str:
        """Why the arming request did not arm it, or ""."""
        before = self.refusal_before_arming()
        if before:
            return before
        if not (self.is_armed or self.is_auto_armed):
            return (
                f"the Crazyflie did not arm (bitfield 0x{self.bitfield:04X}): the arming "
                "request was lost or refused; try again, or restart the Crazyflie"
            )
        return ""


@dataclass(frozen=True)
class StateEstimate:
    """One decoded ``stateEstimateZ`` packet.

    :param state: (13,) model state: position (m), quaternion (w, x, y, z), body
        velocity (m/s), body rates (rad/s).
    :param received_s: link-clock time at which it arrived (s).
    :param raw: the packet's integers in log order; two equal ``raw`` mean the
        estimator did not move (a frozen estimator, see the supervisor).
    """

    state: np.ndarray
    received_s: float
    raw: tuple[int, ...] = ()


@dataclass
class LinkStats:
    """Health of the link, as far as the link knows it.

    :param latency_ms: round-trip latency (ms), nan if unknown (radio: cflib's p95 ping).
    :param packet_loss: fraction of the state log packets that never arrived, 0..1, over
        the last :data:`~cf_overtake.hardware.link_health.LOSS_WINDOW` expected ones:
        gaps in the firmware's log timestamps (nan before two packets). Packets the
        radio resent until they got through are not lost: see ``retries``.
    :param retries: mean radio retries per packet (radio: (100 - cflib's link quality)
        / 10, which never says whether a packet was finally lost), nan if unknown.
    :param estimates_received: state packets received (-).
    :param setpoints_sent: setpoints handed to the link (-).
    """

    latency_ms: float = float("nan")
    packet_loss: float = float("nan")
    retries: float = float("nan")
    estimates_received: int = 0
    setpoints_sent: int = 0
    extra: dict[str, float] = field(default_factory=dict)


class Link(ABC):
    """A connection to one Crazyflie; a context manager (``open`` / ``close``)."""

    def __enter__(self) -> Link:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @abstractmethod
    def open(self) -> None:
        """Connect, configure the estimator and controller, and start logging.

        Raises :class:`NoRadioError` or :class:`LinkConnectionError` with a message for
        the user; never blocks longer than its timeouts.
        """

    @abstractmethod
    def close(self) -> None:
        """Stop logging and disconnect; safe to call twice or after a failed open."""

    @abstractmethod
    def now(self) -> float:
        """The link's clock (s)."""

    @abstractmethod
    def sleep_until(self, t_s: float) -> None:
        """Wait until the link clock reads t_s (s); returns at once if it is past."""

    @abstractmethod
    def latest_estimate(self) -> StateEstimate | None:
        """The last state estimate received, or None before the first one."""

    def wait_for_estimate(self, newer_than_s: float, until_s: float) -> None:
        """Wait until an estimate received after ``newer_than_s`` is there, or until
        ``until_s`` (link clock, s). Polls every millisecond; links may do better."""
        while True:
            estimate = self.latest_estimate()
            now = self.now()
            if (estimate is not None and estimate.received_s > newer_than_s) or now >= until_s:
                return
            self.sleep_until(min(now + 0.001, until_s))

    def true_state(self) -> np.ndarray | None:
        """A simulator's true state (13,) for the flight log; None on a real drone."""
        return None

    @abstractmethod
    def battery_voltage(self) -> float | None:
        """The last battery voltage received (V), or None before the first one."""

    @abstractmethod
    def supervisor_state(self) -> SupervisorState | None:
        """Read the firmware supervisor's state (bounded wait); None if it did not answer."""

    @abstractmethod
    def arm(self) -> None:
        """Ask the supervisor to arm the motors (``cf.supervisor.send_arming_request(True)``)."""

    @abstractmethod
    def send_setpoint(self, setpoint: AttitudeSetpoint) -> None:
        """Send one attitude setpoint (``cf.commander.send_setpoint``)."""

    @abstractmethod
    def send_stop(self) -> None:
        """End the setpoint stream: ``send_stop_setpoint()``, ``send_notify_setpoint_stop()``."""

    @property
    @abstractmethod
    def link_lost(self) -> bool:
        """True once the connection is lost (cflib's ``connection_lost``)."""

    @abstractmethod
    def stats(self) -> LinkStats:
        """Latency, packet loss and counters."""


@runtime_checkable
class HighLevelCommander(Protocol):
    """A link that can fly the firmware's high-level commander (cflib's
    ``cf.high_level_commander``) and feed the supervisor's emergency-stop watchdog: what
    the obstacle drone is flown with (checked once, when the obstacle drone is made)."""

    def takeoff(self, height_m: float, duration_s: float) -> None:
        """Climb vertically to ``height_m`` (m, world) in ``duration_s`` (s), yaw 0."""

    def go_to(self, position_m: Sequence[float], duration_s: float, linear: bool) -> None:
        """Fly to ``position_m`` (m, world) in ``duration_s`` (s), yaw 0; ``linear``: at a
        constant velocity (else the firmware's smooth polynomial, at rest at the end)."""

    def land(self, height_m: float, duration_s: float) -> None:
        """Descend vertically to ``height_m`` (m, world) in ``duration_s`` (s); the
        firmware stops the motors when the landing plan ends."""

    def stop_high_level(self) -> None:
        """The high-level commander's stop: motors off at once."""

    def feed_watchdog(self) -> None:
        """Feed the supervisor's emergency-stop watchdog: once fed, the firmware stops
        the motors (and locks) if the next feed is more than 1 s late (a lost link)."""
