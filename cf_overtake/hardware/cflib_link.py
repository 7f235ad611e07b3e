"""The real link: a Crazyflie 2.1 through cflib and a Crazyradio.

On :meth:`CflibLink.open` it checks that a radio (and a Crazyflie) is there, connects
with a timeout, waits (bounded) for every parameter value, selects the EKF
(``stabilizer.estimator = 2``) and the PID controller (``stabilizer.controller = 1``),
resets the EKF, and starts two log blocks: the state (``stateEstimateZ``, 22 bytes, one
block, 50 Hz) and the battery (``pm.vbat``). Packet
loss is counted from the gaps in the state log's timestamps, radio retries come from
``cf.link_statistics`` (link quality), latency from its ping; ``cf.connection_lost``
marks the link lost. The supervisor's state is read with ``cf.supervisor.read_bitfield``.
It is also a :class:`~cf_overtake.hardware.link.HighLevelCommander` (take-off, go-to,
land and stop through ``cf.high_level_commander``; the supervisor's emergency-stop
watchdog) and a :class:`~cf_overtake.hardware.trajectory.TrajectoryCommander` (poly4d
pieces written to the trajectory memory, defined and started), how the obstacle drone
is flown.

Every wait on cflib is bounded by our own timeout (cflib's ``Param.set_value`` alone
waits 60 s for the parameter download, then raises a bare ``Exception``): a Crazyflie
that does not answer is a :class:`~cf_overtake.hardware.link.LinkConnectionError`
with one line, never a hang or a traceback. The TOCs are cached in the user cache
folder (:func:`default_cache_dir`), so a reconnect does not download them again.

Tests fake the Crazyflie with ``MagicMock(spec=Crazyflie)`` and real ``Caller``
objects, as cflib's own tests do; pass it as ``crazyflie=``.

The parts it uses live beside it (and are importable from here as before):
:mod:`~cf_overtake.hardware.cflib_radio` (drivers, scan, URI, cache folder, the bounded
call), :mod:`~cf_overtake.hardware.cflib_params` (estimator and controller),
:mod:`~cf_overtake.hardware.cflib_logs` (the log blocks). This module holds the
connection, the callbacks and the Link API (commander, supervisor).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.mem import MemoryElement, Poly4D
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

from cf_overtake.hardware.cflib_logs import make_battery_log_config, make_state_log_config
from cf_overtake.hardware.cflib_params import select_ekf_and_pid
from cf_overtake.hardware.cflib_radio import (
    DEFAULT_URI,
    SIM_HINT,
    bounded,
    default_cache_dir,
    default_uri,
    find_crazyflies,
    init_drivers,
)
from cf_overtake.hardware.conversions import (
    BATTERY_VARIABLE,
    STATE_ESTIMATE_VARIABLES,
    AttitudeSetpoint,
    decode_state_estimate,
)
from cf_overtake.hardware.link import (
    Link,
    LinkConnectionError,
    LinkStats,
    StateEstimate,
    SupervisorState,
)
from cf_overtake.hardware.link_health import StreamLossMeter, retries_from_link_quality
from cf_overtake.hardware.trajectory import TrajectoryPiece, TrajectoryUploadError, pack_pieces

__all__ = [
    "CflibLink",
    "DEFAULT_URI",
    "default_uri",
    "default_cache_dir",
    "init_drivers",
    "find_crazyflies",
    "make_state_log_config",
]

SUPERVISOR_PROTOCOL_VERSION = 12
"""CRTP protocol version from which the firmware answers supervisor state requests."""

SUPERVISOR_COMMAND_CHANNEL = 1
EMERGENCY_STOP_WATCHDOG = 0x04
"""The supervisor's ``CMD_EMERGENCY_STOP_WATCHDOG`` (``crtp_supervisor.c``): cflib names
it but sends it only through the deprecated localization port, so it is sent here."""

logger = logging.getLogger(__name__)

STOP_FLUSH_S = 0.1
"""Wait after the stop sequence before the link may close (s)."""

TRAJECTORY_UPLOAD_TIMEOUT_S = 10.0
"""Longest wait for a trajectory's memory write (s): cflib writes 24 bytes a packet and
waits for each answer (4 pieces, 528 bytes: 22 round trips)."""


class CflibLink(Link):
    """A Crazyflie over cflib.

    :param uri: e.g. ``radio://0/80/2M/E7E7E7E7E7`` (default: :func:`default_uri`).
    :param crazyflie: a ``Crazyflie`` to use (tests pass a mock); one is made otherwise.
    :param probe: scan for the radio first (:func:`find_crazyflies`); off for mocks.
    :param connect_timeout_s: longest wait for the connection (s).
    :param scan_timeout_s: longest wait for the radio scan (s).
    :param state_period_ms: period of the state log block (ms).
    :param battery_period_ms: period of the battery log block (ms).
    :param cache_dir: cflib's TOC cache directory (faster reconnects); None = the user
        cache folder (:func:`default_cache_dir`).
    :param param_timeout_s: longest wait for the parameter download after the
        connection, and for each configuration step (s).
    :param supervisor_timeout_s: longest wait for the supervisor's state (s).
    :param truth: the true state (13,) of a simulated drone behind cflib (the virtual
        Crazyflie), for the flight log; None on the radio.
    """

    def __init__(
        self,
        uri: str | None = None,
        *,
        crazyflie: Crazyflie | None = None,
        probe: bool = True,
        connect_timeout_s: float = 10.0,
        scan_timeout_s: float = 10.0,
        state_period_ms: int = 20,
        battery_period_ms: int = 100,
        cache_dir: str | Path | None = None,
        param_timeout_s: float = 5.0,
        supervisor_timeout_s: float = 1.0,
        truth: Callable[[], Any] | None = None,
    ) -> None:
        self.uri = uri or default_uri()
        self._cf = crazyflie
        self._probe = probe
        self._connect_timeout_s = connect_timeout_s
        self._scan_timeout_s = scan_timeout_s
        self._state_period_ms = state_period_ms
        self._battery_period_ms = battery_period_ms
        self._cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self._param_timeout_s = param_timeout_s
        self._supervisor_timeout_s = supervisor_timeout_s
        self._truth = truth
        self._lock = threading.Lock()
        self._connected = threading.Event()
        self._params_ready = threading.Event()
        self._loss = StreamLossMeter(state_period_ms)
        self._failure: str | None = None
        self._lost = False
        self._is_open = False
        self._estimate: StateEstimate | None = None
        self._vbat: float | None = None
        self._stats = LinkStats()
        self._log_configs: list[LogConfig] = []

    # ------------------------------------------------------------------ connection
    def open(self) -> None:
        if self._probe:
            find_crazyflies(self.uri, self._scan_timeout_s)
        else:
            init_drivers()
        if self._cf is None:
            self._cf = Crazyflie(rw_cache=self._prepare_cache())
        cf = self._cf
        cf.connected.add_callback(self._on_connected)
        cf.fully_connected.add_callback(self._on_fully_connected)
        cf.connection_failed.add_callback(self._on_connection_failed)
        cf.connection_lost.add_callback(self._on_connection_lost)
        cf.disconnected.add_callback(self._on_disconnected)
        logger.info("connecting to %s", self.uri)
        try:
            cf.open_link(self.uri)
        except Exception as exc:
            self._failure = str(exc)
        if not self._connected.wait(self._connect_timeout_s) or self._failure:
            reason = self._failure or f"no answer within {self._connect_timeout_s:.0f} s"
            self._safe_close_link()
            raise LinkConnectionError(
                f"could not connect to {self.uri}: {reason.strip().splitlines()[0]}. "
                f"Is the Crazyflie on and the URI right? {SIM_HINT}"
            )
        self._is_open = True
        try:
            if not self._params_ready.wait(self._param_timeout_s) and not self._lost:
                raise LinkConnectionError(
                    f"{self.uri} connected but did not send every parameter value within "
                    f"{self._param_timeout_s:.1f} s (a lossy link or a firmware that does "
                    "not answer a parameter read): restart the Crazyflie, move closer, or "
                    "raise the timeout"
                )
            self._configure()
        except Exception:
            self.close()
            raise

    def _prepare_cache(self) -> str | None:
        try:
            self._cache_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            logger.warning("no TOC cache (%s): every connect downloads the TOCs", exc)
            return None
        return str(self._cache_dir)

    def _configure(self) -> None:
        cf = self._cf
        assert cf is not None
        select_ekf_and_pid(cf, self._param_timeout_s, sleep=time.sleep)

        state_config = make_state_log_config(self._state_period_ms)
        battery_config = make_battery_log_config(self._battery_period_ms)
        for config, callback in (
            (state_config, self._on_state),
            (battery_config, self._on_battery),
        ):
            try:
                cf.log.add_config(config)
            except (KeyError, AttributeError) as exc:
                raise LinkConnectionError(
                    f"the Crazyflie refused log block {config.name!r}: {exc}. "
                    "Is its firmware recent (it needs the stateEstimateZ group)?"
                ) from exc
            config.data_received_cb.add_callback(callback)
            config.error_cb.add_callback(self._on_log_error)
            config.start()
            self._log_configs.append(config)

        stats = cf.link_statistics
        stats.link_quality_updated.add_callback(self._on_link_quality)
        stats.latency_updated.add_callback(self._on_latency)

    def close(self) -> None:
        cf = self._cf
        if cf is None:
            return
        for config in self._log_configs:
            with contextlib.suppress(Exception):
                config.stop()
        self._log_configs.clear()
        if self._is_open:
            self._is_open = False
            self._safe_close_link()

    def _safe_close_link(self) -> None:
        with contextlib.suppress(Exception):
            self._cf.close_link()  # type: ignore[union-attr]

    # ------------------------------------------------------------------ callbacks
    def _on_connected(self, link_uri: str) -> None:
        self._connected.set()

    def _on_fully_connected(self, link_uri: str) -> None:
        self._params_ready.set()

    def _on_connection_failed(self, link_uri: str, msg: str) -> None:
        self._failure = msg or "connection failed"
        self._connected.set()

    def _on_connection_lost(self, link_uri: str, msg: str) -> None:
        logger.warning("connection to %s lost: %s", link_uri, msg)
        self._lost = True

    def _on_disconnected(self, link_uri: str) -> None:
        if self._is_open:
            self._lost = True

    def _on_state(self, timestamp_ms: int, data: dict[str, int], config: LogConfig) -> None:
        state = decode_state_estimate(data)
        raw = tuple(int(data[name]) for name, _ in STATE_ESTIMATE_VARIABLES)
        with self._lock:
            self._estimate = StateEstimate(state=state, received_s=time.monotonic(), raw=raw)
            self._stats.estimates_received += 1
            self._loss.add(timestamp_ms)

    def _on_battery(self, timestamp_ms: int, data: dict[str, float], config: LogConfig) -> None:
        with self._lock:
            self._vbat = float(data[BATTERY_VARIABLE[0]])

    def _on_log_error(self, config: LogConfig, msg: str) -> None:
        logger.error("log block %s failed: %s", config.name, msg)

    def _on_link_quality(self, quality_percent: float) -> None:
        with self._lock:
            self._stats.retries = retries_from_link_quality(quality_percent)

    def _on_latency(self, latency_ms: float) -> None:
        with self._lock:
            self._stats.latency_ms = float(latency_ms)

    # ------------------------------------------------------------------ Link API
    def now(self) -> float:
        return time.monotonic()

    def true_state(self) -> Any:
        return None if self._truth is None else self._truth()

    def sleep_until(self, t_s: float) -> None:
        delay = t_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)

    def latest_estimate(self) -> StateEstimate | None:
        with self._lock:
            return self._estimate

    def battery_voltage(self) -> float | None:
        with self._lock:
            return self._vbat

    def supervisor_state(self) -> SupervisorState | None:
        cf = self._require_cf()
        try:
            version = int(cf.platform.get_protocol_version())
        except Exception:  # a mock or an odd platform: try the read
            version = SUPERVISOR_PROTOCOL_VERSION
        if version < SUPERVISOR_PROTOCOL_VERSION:
            logger.warning(
                "firmware protocol %d has no supervisor state: update the firmware", version
            )
            return None
        bitfield = bounded(
            "reading the supervisor state",
            lambda: int(cf.supervisor.read_bitfield()),
            self._supervisor_timeout_s,
        )
        return SupervisorState(bitfield)

    def arm(self) -> None:
        self._require_cf().supervisor.send_arming_request(True)

    def send_setpoint(self, setpoint: AttitudeSetpoint) -> None:
        self._require_cf().commander.send_setpoint(*setpoint.as_args())
        self._stats.setpoints_sent += 1

    def send_stop(self) -> None:
        cf = self._require_cf()
        try:
            cf.commander.send_stop_setpoint()
        finally:
            cf.commander.send_notify_setpoint_stop()
            # cflib does not flush its queue when the link closes: let the two packets
            # leave first (as cflib's examples/motors/ramp.py does).
            time.sleep(STOP_FLUSH_S)

    # ------------------------------------------------------------------ high level
    def takeoff(self, height_m: float, duration_s: float) -> None:
        self._require_cf().high_level_commander.takeoff(height_m, duration_s, yaw=0.0)

    def go_to(self, position_m: Sequence[float], duration_s: float, linear: bool) -> None:
        x, y, z = (float(v) for v in position_m)
        self._require_cf().high_level_commander.go_to(x, y, z, 0.0, duration_s, linear=linear)

    def land(self, height_m: float, duration_s: float) -> None:
        self._require_cf().high_level_commander.land(height_m, duration_s, yaw=0.0)

    def stop_high_level(self) -> None:
        self._require_cf().high_level_commander.stop()

    def feed_watchdog(self) -> None:
        packet = CRTPPacket()
        packet.set_header(CRTPPort.SUPERVISOR, SUPERVISOR_COMMAND_CHANNEL)
        packet.data = (EMERGENCY_STOP_WATCHDOG,)
        self._require_cf().send_packet(packet)

    def upload_trajectory(self, trajectory_id: int, pieces: Sequence[TrajectoryPiece]) -> bool:
        cf = self._require_cf()
        pack_pieces(pieces)  # raises if they do not fit
        memories = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        if not memories:
            return False
        memory = memories[0]
        memory.trajectory = [
            Poly4D(
                piece.duration_s,
                *(Poly4D.Poly(list(map(float, axis))) for axis in piece.coefficients),
                Poly4D.Poly([0.0] * 8),
            )
            for piece in pieces
        ]
        done, failed = threading.Event(), threading.Event()
        memory.write_data(lambda *_: done.set(), lambda *_: (failed.set(), done.set()))
        if not done.wait(TRAJECTORY_UPLOAD_TIMEOUT_S) or failed.is_set():
            why = "refused by the drone" if failed.is_set() else "no answer"
            raise TrajectoryUploadError(
                f"{self.uri}: writing the {len(pieces)}-piece trajectory to its memory "
                f"failed ({why} within {TRAJECTORY_UPLOAD_TIMEOUT_S:.0f} s): check the link"
            )
        cf.high_level_commander.define_trajectory(trajectory_id, 0, len(pieces))
        return True

    def start_trajectory(self, trajectory_id: int, time_scale: float = 1.0) -> None:
        self._require_cf().high_level_commander.start_trajectory(
            trajectory_id, time_scale, relative_position=False
        )

    @property
    def link_lost(self) -> bool:
        return self._lost

    def stats(self) -> LinkStats:
        with self._lock:
            return LinkStats(
                latency_ms=self._stats.latency_ms,
                packet_loss=self._loss.loss,
                retries=self._stats.retries,
                estimates_received=self._stats.estimates_received,
                setpoints_sent=self._stats.setpoints_sent,
            )

    def _require_cf(self) -> Crazyflie:
        if self._cf is None or not self._is_open:
            raise LinkConnectionError(f"the link to {self.uri} is not open")
        return self._cf
