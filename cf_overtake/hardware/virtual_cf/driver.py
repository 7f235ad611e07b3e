"""A cflib CRTP link driver for the virtual Crazyflie: URIs ``sim://<name>``.

cflib picks a driver by URI (``cflib.crtp.get_link_driver``); :func:`install` adds
:class:`VirtualCrazyflieDriver` to its list, and :func:`register` makes a URI for one
virtual Crazyflie's settings. Everything above this driver is cflib's own code and the
project's :class:`~cf_overtake.hardware.cflib_link.CflibLink`: the same path as the
Crazyradio.

The driver runs the firmware in real time in a thread (cflib's timeouts, resends and
pings run on the wall clock, so this path cannot run faster than real time; the
``--fast`` path is :class:`~cf_overtake.hardware.sim_link.SimLink`). The radio between
them (:class:`VirtualRadio`) delays each packet, loses single radio attempts (the
Crazyradio then retries, up to ``max_retries`` times; the packet is lost only if every
attempt is) and reports cflib's link quality, 100 - 10 x mean retries. The faults of
:class:`~cf_overtake.hardware.sim_link.FaultPlan` apply: a link drop (every attempt
lost; cflib hears "Too many packets lost" after ``link_lost_after_s``), extra loss of
whole packets, a latency spike, a frozen estimator.

Two drones in one world: :func:`register_two_drones` makes two URIs whose drones share
one :class:`~cf_overtake.hardware.two_drone_world.TwoDroneWorld` (built when the first
of them connects; both firmwares then run on the world's clock, whose zero is that
first connection: the fault times of both radios count from it). Each URI is a link
of its own, with its own radio, as two Crazyflies on two addresses are.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import re
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from cflib.crtp.crtpdriver import CRTPDriver
from cflib.crtp.crtpstack import CRTPPacket
from cflib.crtp.exceptions import WrongUriType

from cf_overtake.envs.scenarios import Scenario
from cf_overtake.hardware.sim_drone import DroneConfig, SimDrone
from cf_overtake.hardware.sim_link import FaultPlan
from cf_overtake.hardware.two_drone_world import ROLES, TwoDroneWorld, TwoDroneWorldConfig
from cf_overtake.hardware.virtual_cf.firmware import FirmwareOptions, Packet, VirtualFirmware
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS, CrazyflieParams, FirmwareParams

__all__ = [
    "URI_SCHEME",
    "VirtualRadio",
    "VirtualCrazyflieConfig",
    "VirtualCrazyflieDriver",
    "install",
    "register",
    "register_two_drones",
    "running_firmware",
    "running_world",
    "drop_link",
    "WorldSlot",
]

logger = logging.getLogger(__name__)

URI_SCHEME = "sim://"
_URI = re.compile(r"^sim://([A-Za-z0-9_.-]+)$")

FLY_ON_AFTER_CLOSE_S = 30.0
"""Closing the link (the host's ``close_link``, or cflib's after a lost link) ends the
radio, not the drone: a drone of its own world flies on (its firmware, its on-board
app, its watchdog) until it rests on the floor with the motors off, for at most this
long of firmware time (s), then its simulation ends."""


@dataclass(frozen=True)
class VirtualRadio:
    """The radio between cflib and the virtual Crazyflie.

    :param uplink_latency_s: host -> drone (s).
    :param downlink_latency_s: drone -> host (s).
    :param jitter_s: standard deviation of an extra delay >= 0 (s).
    :param attempt_loss: probability that one radio attempt fails, each way (-).
    :param max_retries: retries of a failed attempt before the packet is lost (-).
    :param retry_s: delay each retry adds (s).
    :param link_lost_after_s: cflib is told the link is lost after this long without
        one packet through (s).
    :param quality_period_s: how often the link quality is reported (s).
    """

    uplink_latency_s: float = 0.005
    downlink_latency_s: float = 0.010
    jitter_s: float = 0.001
    attempt_loss: float = 0.0
    max_retries: int = 3
    retry_s: float = 0.0005
    link_lost_after_s: float = 0.3
    quality_period_s: float = 0.1


@dataclass(frozen=True)
class WorldSlot:
    """A drone of a shared two-drone world.

    :param world: the world's settings (both drones, the downwash).
    :param role: which of its drones (``ego`` or ``obstacle``).
    :param key: the world's name in the registry (both drones' slots share it).
    """

    world: TwoDroneWorldConfig
    role: str
    key: str

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(
                f"unknown drone {self.role!r} of a two-drone world; choose from {ROLES}"
            )


@dataclass(frozen=True)
class VirtualCrazyflieConfig:
    """One virtual Crazyflie: the drone, its firmware's failures, the radio, the faults.

    :param scenario: where the drone stands (the start, plus ``drone.start_offset_m``).
    :param drone: mass, motors, battery, estimator noise, a locked supervisor.
    :param firmware_options: parameters never answered, a frozen estimator.
    :param radio: latency, loss, retries.
    :param faults: link drop, extra loss, latency spike (times from the connection, s).
    :param params: the nominal parameters (the firmware's model of the drone).
    :param firmware: the firmware's constants.
    :param seed: of the noise and the radio's draws.
    :param slot: the drone is one of a two-drone world (its drone, scenario, parameters
        and noise seed are the world's, not ``drone``, ``scenario`` ...); None: its own.
    :param onboard_app: the on-board app's host build
        (:func:`cf_overtake.onboard.host_app.app_library`): the firmware runs it as its
        app (a fresh copy per connection); None: no app.
    """

    scenario: Scenario
    drone: DroneConfig = field(default_factory=DroneConfig)
    firmware_options: FirmwareOptions = field(default_factory=FirmwareOptions)
    radio: VirtualRadio = field(default_factory=VirtualRadio)
    faults: FaultPlan = field(default_factory=FaultPlan)
    params: CrazyflieParams = DEFAULT_PARAMS
    firmware: FirmwareParams = DEFAULT_FIRMWARE
    seed: int = 0
    slot: WorldSlot | None = None
    onboard_app: str | None = None


_registry: dict[str, VirtualCrazyflieConfig] = {}
_running: dict[str, VirtualFirmware] = {}
_drivers: dict[str, VirtualCrazyflieDriver] = {}
_worlds: dict[str, TwoDroneWorld] = {}
_world_t0: dict[str, float] = {}
_names = itertools.count()
_lock = threading.Lock()


def register(config: VirtualCrazyflieConfig, name: str | None = None) -> str:
    """Make a URI for ``config``; cflib connecting to it starts a fresh drone."""
    with _lock:
        name = name or f"cf{next(_names)}"
        _registry[name] = config
    return URI_SCHEME + name


def register_two_drones(
    world: TwoDroneWorldConfig,
    ego: VirtualCrazyflieConfig | None = None,
    obstacle: VirtualCrazyflieConfig | None = None,
    name: str | None = None,
) -> tuple[str, str]:
    """Two URIs, the ego's and the obstacle drone's, for one world; ``ego`` and
    ``obstacle`` give each link's radio, faults and firmware options (their drone
    settings are the world's). Returns (ego URI, obstacle URI)."""
    with _lock:
        key = name or f"world{next(_names)}"
    uris = []
    for role, config in (("ego", ego), ("obstacle", obstacle)):
        base = config or VirtualCrazyflieConfig(world.scenario)
        slot = WorldSlot(world, role, key)
        uris.append(register(replace(base, scenario=world.scenario, slot=slot), f"{key}-{role}"))
    return uris[0], uris[1]


def running_world(uri: str) -> TwoDroneWorld | None:
    """The two-drone world behind ``uri`` (once one of its drones has connected)."""
    match = _URI.match(uri)
    config = None if match is None else _registry.get(match.group(1))
    if config is None or config.slot is None:
        return None
    return _worlds.get(config.slot.key)


def _world(slot: WorldSlot) -> tuple[TwoDroneWorld, float]:
    """The slot's world (built at its first connection) and its clock's zero (monotonic s)."""
    with _lock:
        if slot.key not in _worlds:
            _worlds[slot.key] = TwoDroneWorld(slot.world)
            _world_t0[slot.key] = time.monotonic()
        return _worlds[slot.key], _world_t0[slot.key]


def drop_link(uri: str) -> None:
    """From now on every packet of ``uri``'s radio is lost, both ways (a link drop at a
    moment chosen while flying, rather than at ``FaultPlan.link_drop_at_s``)."""
    match = _URI.match(uri)
    driver = None if match is None else _drivers.get(match.group(1))
    if driver is None:
        raise ValueError(f"no connected virtual Crazyflie {uri}")
    driver.dropped = True


def running_firmware(uri: str) -> VirtualFirmware | None:
    """The firmware behind ``uri`` since its last connection (to inspect the drone)."""
    match = _URI.match(uri)
    return None if match is None else _running.get(match.group(1))


def install() -> None:
    """Let cflib open ``sim://`` URIs (after ``cflib.crtp.init_drivers``; idempotent)."""
    from cf_overtake.hardware.cflib_link import init_drivers

    init_drivers()
    import cflib.crtp

    if VirtualCrazyflieDriver not in cflib.crtp.CLASSES:
        cflib.crtp.CLASSES.insert(0, VirtualCrazyflieDriver)


class VirtualCrazyflieDriver(CRTPDriver):
    """cflib's view of the virtual Crazyflie (see the module doc)."""

    def __init__(self) -> None:
        super().__init__()
        self.uri = ""
        # A packet can be lost for good (every retry failed): cflib resends requests
        # that expect an answer, as it does over the Crazyradio.
        self.needs_resending = True
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        """Notified when a packet is queued for the host (cflib's reader waits on it)."""
        self._uplink: list[tuple[float, int, Packet]] = []
        self._downlink: list[tuple[float, int, Packet]] = []
        self._order = itertools.count()
        self._retries: deque[int] = deque(maxlen=100)
        self._last_through_s = 0.0
        self._last_down_s = 0.0
        self._last_up_s = 0.0
        self._link_error_sent = False
        self.dropped = False
        """Every packet lost from now on (:func:`drop_link`)."""
        self.firmware: VirtualFirmware | None = None
        """The firmware since :meth:`connect`."""
        self._radio_closed = threading.Event()
        self._own_world = False
        """The drone is alone in its world (it flies on after the radio closes)."""

    # ------------------------------------------------------------------ cflib API
    def connect(self, uri: str, radio_link_statistics_callback: Any, link_error_callback: Any):
        match = _URI.match(uri)
        if match is None:
            raise WrongUriType("Not a virtual Crazyflie URI")
        name = match.group(1)
        if name not in _registry:
            raise Exception(f"no virtual Crazyflie {uri}: register it first")
        cfg = _registry[name]
        self.uri = uri
        self.config = cfg
        self._own_world = cfg.slot is None
        self._statistics_cb = radio_link_statistics_callback
        self._error_cb = link_error_callback
        self._rng = np.random.default_rng(cfg.seed + 7919)
        options = cfg.firmware_options
        if cfg.faults.freeze_estimator_at_s is not None:
            options = FirmwareOptions(options.silent_params, cfg.faults.freeze_estimator_at_s)
        app = None
        if cfg.onboard_app is not None:
            from cf_overtake.onboard.host_app import HostApp

            app = HostApp(cfg.onboard_app)
        if cfg.slot is None:
            drone = SimDrone(
                cfg.scenario, cfg.drone, cfg.params, cfg.firmware, np.random.default_rng(cfg.seed)
            )
            self.firmware = VirtualFirmware(drone, options, app=app)
            self._t0 = time.monotonic()
        else:
            world, self._t0 = _world(cfg.slot)
            self.firmware = VirtualFirmware(world.drone(cfg.slot.role), options, world, app)
            world.listen(cfg.slot.role, self.firmware.on_step)
        _running[name] = self.firmware
        _drivers[name] = self
        self._last_through_s = self.now()  # a drone joining a running world is not silent
        self._thread = threading.Thread(target=self._run, name=f"virtual-cf-{name}", daemon=True)
        self._thread.start()

    def send_packet(self, pk: CRTPPacket) -> None:
        packet = (pk.port, pk.channel, bytes(pk.data))
        with self._lock:  # the radio's draws and its in-order queue, from any thread
            arrives = self._through(self.now(), self.config.radio.uplink_latency_s)
            if arrives is None:
                return
            arrives = max(arrives, self._last_up_s)  # in order, as the radio delivers
            self._last_up_s = arrives
            heapq.heappush(self._uplink, (arrives, next(self._order), packet))

    def receive_packet(self, wait: float = 0) -> CRTPPacket | None:
        deadline = None if wait < 0 else time.monotonic() + wait
        with self._arrived:
            while True:
                now = self.now()
                if self._downlink and self._downlink[0][0] <= now:
                    _, _, (port, channel, data) = heapq.heappop(self._downlink)
                    packet = CRTPPacket()
                    packet.set_header(port, channel)
                    packet.data = data
                    return packet
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                # Sleep until the next packet is due, a new one is queued, or the wait ends.
                due = self._downlink[0][0] - now if self._downlink else 0.05
                self._arrived.wait(max(min(due, 0.05) if left is None else min(due, left), 0.0))

    def get_status(self) -> str:
        return "virtual Crazyflie (simulation)"

    def get_name(self) -> str:
        return "virtual"

    def scan_interface(self, address: Any = None) -> list:
        return [[URI_SCHEME + name, ""] for name in _registry]

    def close(self) -> None:
        """The radio ends; a drone in its own world flies on until it rests
        (:data:`FLY_ON_AFTER_CLOSE_S`), a drone of a shared world stops with it."""
        self._radio_closed.set()
        with self._arrived:
            self._arrived.notify_all()
        if self._own_world and self._thread is not None and self._thread.is_alive():
            return  # the simulation thread ends itself once the drone rests
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(1.0)
        if self.firmware is not None and (self._thread is None or not self._thread.is_alive()):
            self.firmware.close()  # the app's task ends once the firmware no longer runs

    # ------------------------------------------------------------------ the radio
    def now(self) -> float:
        """Firmware time since the connection (s)."""
        return time.monotonic() - self._t0

    def _through(self, t: float, latency_s: float) -> float | None:
        """When a packet sent at t arrives, or None if every attempt failed (call with
        the lock held)."""
        radio, faults = self.config.radio, self.config.faults
        if self.dropped or (faults.link_drop_at_s is not None and t >= faults.link_drop_at_s):
            return None
        retries = 0
        while self._rng.random() < radio.attempt_loss:
            retries += 1
            if retries > radio.max_retries:
                self._retries.append(radio.max_retries)
                return None
        self._retries.append(retries)
        if self._rng.random() < faults.packet_loss:
            return None
        spike = 0.0
        if faults.latency_spike_at_s is not None and (
            faults.latency_spike_at_s
            <= t
            < faults.latency_spike_at_s + faults.latency_spike_duration_s
        ):
            spike = faults.latency_spike_s
        self._last_through_s = t
        jitter = abs(self._rng.normal(0.0, radio.jitter_s)) if radio.jitter_s > 0 else 0.0
        return t + latency_s + retries * radio.retry_s + spike + jitter

    def _send_down(self, t: float, packets: list[Packet]) -> None:
        with self._lock:
            for packet in packets:
                arrives = self._through(t, self.config.radio.downlink_latency_s)
                if arrives is None:
                    continue
                arrives = max(arrives, self._last_down_s)  # in order, as the radio delivers
                self._last_down_s = arrives
                heapq.heappush(self._downlink, (arrives, next(self._order), packet))
                self._arrived.notify_all()

    def _fly_on(self) -> None:
        """After the radio closed: the firmware alone until the drone rests (or
        :data:`FLY_ON_AFTER_CLOSE_S`), in real time; then its app ends."""
        firmware = self.firmware
        assert firmware is not None
        end_s = self.now() + FLY_ON_AFTER_CLOSE_S
        try:
            while not self._stop.is_set() and self.now() < end_s:
                with firmware.lock:
                    firmware.advance_to(self.now())
                    if firmware.at_rest():
                        break
                time.sleep(0.002)
        except Exception:  # a diverged simulation: it stands still from then on
            logger.exception("virtual Crazyflie failed after its link closed")
        finally:
            firmware.close()

    def _run(self) -> None:
        next_quality = 0.0
        while not self._stop.is_set():
            if self._radio_closed.is_set():
                self._fly_on()
                return
            t = self.now()
            due: list[Packet] = []
            with self._lock:
                while self._uplink and self._uplink[0][0] <= t:
                    due.append(heapq.heappop(self._uplink)[2])
            try:
                self._send_down(t, self.firmware.advance_to(t))
                for packet in due:
                    self._send_down(t, self.firmware.handle(*packet))
            except Exception:  # a bug in the emulation: say so, as a link error
                logger.exception("virtual Crazyflie failed")
                if self._error_cb is not None:
                    self._error_cb("virtual Crazyflie failed (see the log)")
                self.firmware.close()
                return
            if t >= next_quality and self._statistics_cb is not None:
                next_quality = t + self.config.radio.quality_period_s
                mean = float(np.mean(self._retries)) if self._retries else 0.0
                self._statistics_cb({"link_quality": max(0.0, 100.0 - 10.0 * mean)})
            silent = t - self._last_through_s
            if not self._link_error_sent and silent > self.config.radio.link_lost_after_s:
                self._link_error_sent = True
                if self._error_cb is not None:
                    self._error_cb("Too many packets lost")
            time.sleep(0.001)
