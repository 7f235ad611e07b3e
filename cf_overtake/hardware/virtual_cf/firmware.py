"""The firmware side of the virtual Crazyflie: CRTP packets in, CRTP packets out.

It answers the ports cflib talks to on connect and in flight, with the firmware's
layouts (``crtpservice.c``, ``platformservice.c``, ``log.c``, ``param_logic.c``,
``crtp_commander.c``, ``crtp_commander_generic.c``, ``supervisor.c``,
``crtp_supervisor.c``, ``mem.c``), written from their public documentation and
sources:

============ ========= ===================================================================
port         channel   what
============ ========= ===================================================================
LINKCTRL 15  0 echo    the same bytes back (cflib's latency ping)
             1 source  "Bitcraze Crazyflie" (cflib then asks for the protocol version)
PLATFORM 13  1 version [0] -> [0, protocol version 12]
             2 app     app-channel packets to the on-board app (with one; no answer)
MEM 4        0/1/2     the trajectory memory, the only one (id 0, type 0x12, 4096 bytes):
                       info, read, write (:mod:`~cf_overtake.hardware.trajectory_memory`)
PARAM 2      0 TOC     v2 info / items (type byte, read-only flag 0x40)
             1 read    [id] -> [id, 0, value]
             2 write   [id, value] -> the value set, echoed
LOG 5        0 TOC     v2 info (+ 16 blocks, 128 operations) / items (type codes of log.h)
             1 control create v2 (stored << 4 | fetch type, id), start (period / 10 ms),
                       stop, delete, reset; answer [cmd, block, errno]
             2 data    [block, timestamp ms (3 bytes LE), values as fetched]
COMMANDER 3  0 rpyt    ``<fffH`` roll, -pitch (cflib's sign), yaw rate, thrust
GENERIC 7    0 / 1     type 0: stop setpoint / meta 0: notify setpoint stop
SETPOINT_HL  0         ``COMMAND_TAKEOFF_2`` ``<BBff?f``, ``COMMAND_LAND_2`` ``<BBff?f``,
8                      ``COMMAND_GO_TO_2`` ``<BBBBfffff``, ``COMMAND_STOP`` ``<BB``,
                       ``COMMAND_DEFINE_TRAJECTORY`` ``<BBBBIB``,
                       ``COMMAND_START_TRAJECTORY(_2)`` ``<BBBBBf`` / ``<BBBBBBf``
                       (:mod:`~cf_overtake.hardware.sim_high_level`); no answer
SUPERVISOR 9 0 info    [0x0C] -> [0x8C, bitfield uint16 LE]
             1 command [0x01, arm] -> [0x81, success, is armed]; [0x03] emergency stop;
                       [0x04] emergency-stop watchdog fed
============ ========= ===================================================================

The drone behind it is a :class:`~cf_overtake.hardware.sim_drone.SimDrone` (the
project's MuJoCo model, onboard attitude loop, commander with thrust lock and watchdog,
supervisor), stepped to the firmware's clock by :meth:`VirtualFirmware.advance_to`.

**An on-board app** (``app``: a :class:`~cf_overtake.onboard.host_app.HostApp`, the C of
``cf_overtake/onboard/app`` built for this machine): its parameters and log variables
join the TOCs (group ``cfo``), the app channel's packets go to it, and at every tick its
task is due (the FreeRTOS tick, 1 ms of firmware time) it runs with the drone's own
estimate (``stateEstimate.*``: the true state plus the estimator's noise, frozen with a
frozen estimator; ``gyro.*`` in deg/s); the setpoints it gives the commander fly the
drone (:class:`~cf_overtake.hardware.sim_drone.AppSetpoint`).
"""

from __future__ import annotations

import errno
import struct
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.hardware.conversions import STATE_ESTIMATE_VARIABLES, AttitudeSetpoint
from cf_overtake.hardware.sim_drone import AppSetpoint, SimDrone
from cf_overtake.hardware.sim_high_level import HL_COMMAND, decode_trajectory_command
from cf_overtake.hardware.trajectory_memory import TrajectoryMemoryPort
from cf_overtake.hardware.virtual_cf.toc import LogVariable, Parameter, Toc, log_format

__all__ = ["VirtualFirmware", "FirmwareOptions", "Packet", "PROTOCOL_VERSION", "Port"]

PROTOCOL_VERSION = 12
"""``CRTP_PROTOCOL_VERSION`` of a firmware with the supervisor port."""

LOG_MAX_BLOCKS = 16
LOG_MAX_OPS = 128
LOG_MAX_PAYLOAD = 26
"""Bytes of values in one log data packet (30 minus block id and timestamp)."""


class Port:
    """CRTP port numbers."""

    CONSOLE = 0
    PARAM = 2
    COMMANDER = 3
    MEM = 4
    LOG = 5
    GENERIC = 7
    SETPOINT_HL = 8
    SUPERVISOR = 9
    PLATFORM = 13
    LINKCTRL = 15


APP_CHANNEL = 2
"""The platform port's app channel (``platformservice.c``; cflib's ``APP_CHANNEL``)."""


Packet = tuple[int, int, bytes]
"""(port, channel, payload)."""


@dataclass
class _Block:
    entries: list[tuple[LogVariable, int]]  # variable, fetch type code
    period_s: float = 0.0
    next_s: float = 0.0
    running: bool = False


@dataclass
class FirmwareOptions:
    """What the virtual firmware does beyond a healthy Crazyflie.

    :param silent_params: parameters whose reads are never answered (a firmware bug, or
        a link that loses exactly those packets).
    :param freeze_estimator_at_s: the estimate stops changing from this time (s).
    """

    silent_params: tuple[str, ...] = ()
    freeze_estimator_at_s: float | None = None


@dataclass
class _Counters:
    toc_items_sent: int = 0
    param_reads: int = 0
    setpoints: int = 0
    log_packets: int = 0


class VirtualFirmware:
    """CRTP in, CRTP out, the drone behind (see the module doc).

    :param drone: the simulated drone, at firmware time 0.
    :param options: failures to emulate.
    :param world: the world the drone shares with another one (it steps them both:
        :class:`~cf_overtake.hardware.two_drone_world.TwoDroneWorld`); None: its own.
    :param app: the on-board app (a :class:`~cf_overtake.onboard.host_app.HostApp`,
        started; :meth:`close` ends it); None: none.
    """

    def __init__(
        self,
        drone: SimDrone,
        options: FirmwareOptions | None = None,
        world: Any = None,
        app: Any = None,
    ) -> None:
        self.drone = drone
        self.app = app
        self._app_estimate: tuple[np.ndarray, ...] | None = None
        self.world = world
        self.lock = world.lock if world is not None else threading.RLock()
        self._outbox: list[Packet] = []
        self.options = options or FirmwareOptions()
        self.counters = _Counters()
        self.memory = TrajectoryMemoryPort(drone.fw.high_level)
        self.history: list[tuple[float, np.ndarray, bool]] = []
        self._next_history_s = 0.0
        self._estimate: tuple[float, dict[str, int]] | None = None
        self._frozen: dict[str, int] | None = None
        self._blocks: dict[int, _Block] = {}
        self.params = self._make_params()
        self.log_variables = self._make_log_variables()
        self.param_toc = Toc([(p.type_byte, p.name) for p in self.params])
        self.log_toc = Toc([(v.type_code, v.name) for v in self.log_variables])

    # ------------------------------------------------------------------ tables
    def _make_params(self) -> list[Parameter]:
        return [
            Parameter("stabilizer.estimator", "uint8_t", 0),
            Parameter("stabilizer.controller", "uint8_t", 0),
            Parameter("stabilizer.stop", "uint8_t", 0),
            Parameter("kalman.resetEstimation", "uint8_t", 0),
            Parameter("commander.enHighLevel", "uint8_t", 0),
            Parameter("supervisor.tmblChckEn", "uint8_t", 1),
            Parameter("pm.lowVoltage", "float", self.drone.firmware.vbat_low_v),
            Parameter("pm.criticalLowVoltage", "float", self.drone.firmware.vbat_critical_v),
            Parameter("firmware.revision0", "uint32_t", 0x2A18FC29, read_only=True),
            Parameter("firmware.modified", "uint8_t", 0, read_only=True),
            *self._app_params(),
        ]

    def _app_params(self) -> list[Parameter]:
        if self.app is None:
            return []
        return [
            Parameter(v.name, v.ctype, v.read(), on_write=v.write, read=v.read)
            for v in self.app.params.values()
        ]

    def _make_log_variables(self) -> list[LogVariable]:
        def estimate(name: str):
            return lambda: float(self._estimate_packet()[name])

        def euler_deg(i: int):
            return lambda: float(np.degrees(quat.to_euler(self.drone.true_state()[3:7])[i]))

        variables = [
            LogVariable(name, ctype, estimate(name)) for name, ctype in STATE_ESTIMATE_VARIABLES
        ]
        return [
            *variables,
            LogVariable("stateEstimate.x", "float", lambda: float(self.drone.true_state()[0])),
            LogVariable("stateEstimate.y", "float", lambda: float(self.drone.true_state()[1])),
            LogVariable("stateEstimate.z", "float", lambda: float(self.drone.true_state()[2])),
            LogVariable("stabilizer.roll", "float", euler_deg(0)),
            LogVariable("stabilizer.pitch", "float", lambda: -euler_deg(1)()),
            LogVariable("stabilizer.yaw", "float", euler_deg(2)),
            LogVariable("pm.vbat", "float", self.drone.battery_v),
            LogVariable("pm.state", "int8_t", lambda: 0.0),
            LogVariable("supervisor.info", "uint16_t", lambda: self.drone.supervisor_bitfield()),
            *(
                LogVariable(v.name, v.ctype, v.read)
                for v in (self.app.logs.values() if self.app is not None else ())
            ),
        ]

    def param(self, name: str) -> Parameter:
        """A parameter by its full name."""
        return self.params[self.param_toc.ids[name]]

    def _estimate_packet(self) -> dict[str, int]:
        t = self.drone.t
        if self._frozen is not None:
            return self._frozen
        if self._estimate is None or self._estimate[0] != t:
            self._estimate = (t, self.drone.estimate_packet())
        freeze = self.options.freeze_estimator_at_s
        if freeze is not None and t >= freeze:
            self._frozen = self._estimate[1]
        return self._estimate[1]

    # ------------------------------------------------------------------ time
    def advance_to(self, t_s: float) -> list[Packet]:
        """Step the drone (and the other drone of a shared world) up to firmware time
        t_s (s); the log packets due on the way."""
        with self.lock:
            if self.world is not None:
                self.world.advance_to(t_s)
            else:
                dt = self.drone.config.physics_dt_s
                while self.drone.t + dt <= t_s + 1e-9:
                    try:
                        self.drone.step()
                    finally:
                        self.on_step(self.drone.t)
            out, self._outbox = self._outbox, []
        return out

    def on_step(self, t: float) -> None:
        """After each physics step at time t (s): the on-board app if its task is due,
        the history, the log packets due."""
        if self.app is not None:
            self._run_app(t)
        if t + 1e-9 >= self._next_history_s:
            self._next_history_s += 0.02
            self.history.append((t, self.drone.true_state(), self.drone.fw.motors_enabled))
        for block_id, block in self._blocks.items():
            if block.running and t + 1e-9 >= block.next_s:
                block.next_s += block.period_s
                self._outbox.append(self._log_data(block_id, block, t))

    def _run_app(self, t: float) -> None:
        """The app's task, if it is due by tick ``t`` (s): the estimate it reads, then its
        setpoint to the commander."""
        tick_ms = int(round(t * 1e3))
        if tick_ms < self.app.next_wake_ms:
            return
        self.app.set_estimate(*self._onboard_estimate(t))
        setpoint = self.app.run(tick_ms)
        if setpoint is None:
            return
        if setpoint.position_m is not None:
            message = AppSetpoint(position_m=setpoint.position_m)
        else:  # the firmware's setpoint_t back to send_setpoint's sense (crtp_commander_rpyt)
            thrust = int(round(setpoint.thrust))
            attitude = AttitudeSetpoint(
                setpoint.roll_deg, -setpoint.pitch_deg, -setpoint.yaw_rate_dps, thrust
            )
            message = AppSetpoint(attitude=attitude)
        self.drone.fw.receive(t, message)
        if setpoint.relaxed:
            self.drone.fw.receive(t, "relax")

    def _onboard_estimate(self, t: float) -> tuple[np.ndarray, ...]:
        """What the app reads: position (m), world velocity (m/s), quaternion (w first),
        body rates (deg/s) of the estimator's output (frozen from ``freeze_estimator_at_s``)."""
        freeze = self.options.freeze_estimator_at_s
        if self._app_estimate is not None and freeze is not None and t >= freeze:
            return self._app_estimate
        s = self.drone.estimate_state()
        q = quat.normalize(s[3:7])
        v_world = quat.rotation_matrix(q) @ s[7:10]
        self._app_estimate = (s[0:3], v_world, q, np.degrees(s[10:13]))
        return self._app_estimate

    def close(self) -> None:
        """End the on-board app's task (the firmware no longer runs)."""
        if self.app is not None:
            self.app.close()

    def _log_data(self, block_id: int, block: _Block, t_s: float) -> Packet:
        timestamp = int(round(t_s * 1e3)) & 0xFFFFFF
        payload = bytearray([block_id]) + timestamp.to_bytes(3, "little")
        for variable, fetch in block.entries:
            value = variable.read()
            fmt = log_format(fetch)
            if fmt not in ("<f", "<e"):
                value = int(value)  # the firmware's C cast
            payload += struct.pack(fmt, value)
        self.counters.log_packets += 1
        return (Port.LOG, 2, bytes(payload))

    # ------------------------------------------------------------------ packets
    def handle(self, port: int, channel: int, data: bytes) -> list[Packet]:
        """The firmware's answers to one packet from the host (at the drone's time)."""
        with self.lock:
            return self._handle(port, channel, data)

    def _handle(self, port: int, channel: int, data: bytes) -> list[Packet]:
        match port:
            case Port.LINKCTRL:
                return self._linkctrl(channel, data)
            case Port.PLATFORM if channel == 1 and data[:1] == b"\x00":
                return [(Port.PLATFORM, 1, bytes([0, PROTOCOL_VERSION]))]
            case Port.PLATFORM if channel == APP_CHANNEL and self.app is not None:
                self.app.push_packet(data)
                return []
            case Port.MEM:
                return [(Port.MEM, c, d) for c, d in self.memory.handle(channel, data)]
            case Port.PARAM:
                return self._param(channel, data)
            case Port.LOG:
                return self._log(channel, data)
            case Port.COMMANDER if channel == 0 and len(data) >= 14:
                roll, wire_pitch, yaw_rate, thrust = struct.unpack("<fffH", data[:14])
                self.counters.setpoints += 1
                setpoint = AttitudeSetpoint(roll, -wire_pitch, yaw_rate, thrust)
                self.drone.fw.receive(self.drone.t, setpoint)
                return []
            case Port.GENERIC if data[:1] == b"\x00":
                self.drone.fw.receive(self.drone.t, "stop" if channel == 0 else "notify")
                return []
            case Port.SUPERVISOR:
                return self._supervisor(channel, data)
            case Port.SETPOINT_HL if channel == 0 and data:
                self._high_level(data)
                return []
        return []

    def _high_level(self, data: bytes) -> None:
        """One high-level commander packet (cflib's layouts); unknown ones are ignored."""
        command, t = data[0], self.drone.t
        match command:
            case c if c == HL_COMMAND["takeoff"] and len(data) >= 15:
                _, _, height, _, _, duration = struct.unpack("<BBff?f", data[:15])
                self.drone.fw.receive(t, ("takeoff", height, duration))
            case c if c == HL_COMMAND["land"] and len(data) >= 15:
                _, _, height, _, _, duration = struct.unpack("<BBff?f", data[:15])
                self.drone.fw.receive(t, ("land", height, duration))
            case c if c == HL_COMMAND["go_to"] and len(data) >= 24:
                _, _, relative, linear, x, y, z, _, duration = struct.unpack(
                    "<BBBBfffff", data[:24]
                )
                self.drone.fw.receive(
                    t, ("go_to", (x, y, z), duration, bool(relative), bool(linear))
                )
            case c if c == HL_COMMAND["stop"]:
                self.drone.fw.receive(t, ("hl_stop",))
            case _ if (message := decode_trajectory_command(data)) is not None:
                self.drone.fw.receive(t, message)  # define / start a trajectory

    def _linkctrl(self, channel: int, data: bytes) -> list[Packet]:
        if channel == 0:
            return [(Port.LINKCTRL, 0, bytes(data))]
        if channel == 1:
            return [(Port.LINKCTRL, 1, b"Bitcraze Crazyflie")]
        return []

    def _param(self, channel: int, data: bytes) -> list[Packet]:
        if channel == 0 and data[:1] == b"\x03":
            return [(Port.PARAM, 0, self.param_toc.info_v2(3))]
        if channel == 0 and data[:1] == b"\x02" and len(data) >= 3:
            self.counters.toc_items_sent += 1
            return [(Port.PARAM, 0, self.param_toc.item_v2(2, int.from_bytes(data[1:3], "little")))]
        if len(data) < 2 or channel not in (1, 2):
            return []
        ident = int.from_bytes(data[:2], "little")
        if not 0 <= ident < len(self.params):
            return []
        parameter = self.params[ident]
        if channel == 1:
            self.counters.param_reads += 1
            if parameter.name in self.options.silent_params:
                return []  # never answered
            return [(Port.PARAM, 1, data[:2] + b"\x00" + parameter.pack())]
        if not parameter.read_only:
            parameter.value = parameter.unpack(data[2:])
            if parameter.on_write is not None:
                parameter.on_write(parameter.value)
        return [(Port.PARAM, 2, data[:2] + parameter.pack())]

    def _log(self, channel: int, data: bytes) -> list[Packet]:
        if channel == 0 and data[:1] == b"\x03":
            extra = bytes([LOG_MAX_BLOCKS, LOG_MAX_OPS])
            return [(Port.LOG, 0, self.log_toc.info_v2(3, extra))]
        if channel == 0 and data[:1] == b"\x02" and len(data) >= 3:
            self.counters.toc_items_sent += 1
            return [(Port.LOG, 0, self.log_toc.item_v2(2, int.from_bytes(data[1:3], "little")))]
        if channel != 1 or not data:
            return []
        command = data[0]
        block_id = data[1] if len(data) > 1 else 0
        status = self._log_control(command, block_id, data[2:])
        return [(Port.LOG, 1, bytes([command, block_id, status]))]

    def _log_control(self, command: int, block_id: int, args: bytes) -> int:
        match command:
            case 6:  # create v2: (stored << 4 | fetch, id lo, id hi) per variable
                if block_id in self._blocks:
                    return errno.EEXIST
                if len(self._blocks) >= LOG_MAX_BLOCKS:
                    return errno.ENOMEM
                block = _Block([])
                status = self._add_entries(block, args)
                if status == 0:
                    self._blocks[block_id] = block
                return status
            case 7:  # append v2: more variables (cflib splits a block over packets)
                block = self._blocks.get(block_id)
                if block is None:
                    return errno.ENOENT
                return self._add_entries(block, args)
            case 3:  # start, period in 10 ms
                block = self._blocks.get(block_id)
                if block is None:
                    return errno.ENOENT
                block.period_s = max(int(args[0]) if args else 1, 1) * 0.01
                block.next_s = self.drone.t
                block.running = True
                return 0
            case 4:  # stop
                if block_id not in self._blocks:
                    return errno.ENOENT
                self._blocks[block_id].running = False
                return 0
            case 2:  # delete
                return 0 if self._blocks.pop(block_id, None) is not None else errno.ENOENT
            case 5:  # reset
                self._blocks.clear()
                return 0
        return errno.ENOEXEC

    def _add_entries(self, block: _Block, args: bytes) -> int:
        entries = list(block.entries)
        for k in range(0, len(args) - 2, 3):
            fetch = args[k] & 0x0F
            ident = int.from_bytes(args[k + 1 : k + 3], "little")
            if not 0 <= ident < len(self.log_variables):
                return errno.ENOENT
            entries.append((self.log_variables[ident], fetch))
        size = sum(struct.calcsize(log_format(fetch)) for _, fetch in entries)
        if size > LOG_MAX_PAYLOAD:
            return errno.E2BIG
        block.entries = entries
        return 0

    def _supervisor(self, channel: int, data: bytes) -> list[Packet]:
        if not data:
            return []
        command = data[0]
        if channel == 0 and command == 0x0C:
            bits = self.drone.supervisor_bitfield()
            return [(Port.SUPERVISOR, 0, bytes([0x8C]) + bits.to_bytes(2, "little"))]
        if channel == 1 and command == 0x01:
            wanted = len(data) > 1 and data[1] != 0
            self.drone.fw.receive(self.drone.t, "arm" if wanted else "disarm")
            armed = self.drone.fw.armed
            return [(Port.SUPERVISOR, 1, bytes([0x81, int(armed == wanted), int(armed)]))]
        if channel == 1 and command == 0x03:  # emergency stop: latched until reboot
            self.drone.fw.shutdown = True
        if channel == 1 and command == 0x04:  # the emergency-stop watchdog fed
            self.drone.fw.receive(self.drone.t, "watchdog")
        return []

    # ------------------------------------------------------------------ inspection
    def true_state(self) -> np.ndarray:
        """The drone's true state (13,)."""
        return self.drone.true_state()

    def at_rest(self) -> bool:
        """On the floor (within 1 mm), still (< 1 cm/s), motors not spinning."""
        with self.lock:
            state = self.drone.true_state()
            on_floor = state[2] <= self.drone.ground_z + 1e-3
            still = float(np.linalg.norm(state[7:10])) < 0.01
            return bool(on_floor and still and not self.drone.motors_running)

    def running_blocks(self) -> Iterable[int]:
        """Ids of the log blocks that are logging."""
        return [i for i, b in self._blocks.items() if b.running]
