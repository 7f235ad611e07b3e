"""The simulated firmware's memory subsystem (CRTP port 4) with its one memory, the
high-level commander's trajectory memory.

Written from the behaviour of the firmware's ``crtp_mem.c`` and of cflib's
``cflib.crazyflie.mem`` (what it asks on connect, what it waits for), not from their
code. Payloads, by channel:

======== =========================================== ===========================================
channel  host -> drone                                drone -> host
======== =========================================== ===========================================
0 info   ``[1]`` how many memories                     ``[1, 1]``
         ``[2, id]`` about memory ``id``               ``[2, id, type 0x12, size uint32 LE, 8 x 0]``
1 read   ``[id, address uint32 LE, length]``           ``[id, address, status, data...]``
2 write  ``[id, address uint32 LE, data...]``          ``[id, address, status]``
======== =========================================== ===========================================

``status`` is 0, or ``EIO`` when the memory refuses (an address or length outside it,
an unknown id). cflib writes 24 bytes per packet and sends the next one when the
previous one's answer comes back.
"""

from __future__ import annotations

import errno
import struct

from cf_overtake.hardware.sim_high_level import HighLevelCommander

__all__ = ["MEM_TYPE_TRAJ", "TRAJECTORY_MEMORY_ID", "TrajectoryMemoryPort"]

MEM_TYPE_TRAJ = 0x12
"""``MEM_TYPE_TRAJ`` (cflib's ``MemoryElement.TYPE_TRAJ``)."""
TRAJECTORY_MEMORY_ID = 0
"""The trajectory memory's id: the only memory of the simulated drone."""
_INFO, _READ, _WRITE = 0, 1, 2
_GET_NUMBER, _GET_INFO = 1, 2


class TrajectoryMemoryPort:
    """Answers the memory port for one drone (see the module doc).

    :param commander: the high-level commander whose trajectory memory it is.
    """

    def __init__(self, commander: HighLevelCommander) -> None:
        self.commander = commander
        self.bytes_written = 0
        """Bytes the host has written into the trajectory memory (-)."""

    def handle(self, channel: int, data: bytes) -> list[tuple[int, bytes]]:
        """The answers (channel, payload) to one packet of the memory port."""
        if channel == _INFO and data[:1] == bytes([_GET_NUMBER]):
            return [(_INFO, bytes([_GET_NUMBER, 1]))]
        if channel == _INFO and len(data) >= 2 and data[0] == _GET_INFO:
            if data[1] != TRAJECTORY_MEMORY_ID:
                return [(_INFO, bytes(data[:2]))]  # no such memory: no details
            size = len(self.commander.memory)
            return [(_INFO, bytes(data[:2]) + struct.pack("<BI", MEM_TYPE_TRAJ, size) + bytes(8))]
        if channel == _READ and len(data) >= 6:
            memory_id, address, length = struct.unpack("<BIB", data[:6])
            got = self.commander.read_memory(address, length)
            if memory_id != TRAJECTORY_MEMORY_ID or got is None:
                return [(_READ, bytes(data[:5]) + bytes([errno.EIO]))]
            return [(_READ, bytes(data[:5]) + bytes([0]) + got)]
        if channel == _WRITE and len(data) >= 5:
            memory_id, address = struct.unpack("<BI", data[:5])
            ok = memory_id == TRAJECTORY_MEMORY_ID and self.commander.write_memory(
                address, bytes(data[5:])
            )
            if ok:
                self.bytes_written += len(data) - 5
            return [(_WRITE, bytes(data[:5]) + bytes([0 if ok else errno.EIO]))]
        return []
