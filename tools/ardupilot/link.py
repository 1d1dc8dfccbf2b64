"""One MAVLink connection to a SITL serial port, as a ground station speaks it (TCP, blocking I/O).

:class:`SitlLink` connects to ``tcp:127.0.0.1:PORT`` (a SITL serial port is a TCP server that
serves one client at a time: ``libraries/AP_HAL_SITL/UARTDriver.cpp``), parses the byte stream
with cotrack's sans-IO codec (:class:`protocol.mavlink_codec.MavlinkCodec`) and keeps what the
take-off needs of the autopilot's messages in a :class:`VehicleState`. It speaks as system 255
(ArduPlane's ``MAV_GCS_SYSID``, the only sender its GCS failsafe counts, whatever the heartbeat's
type: ``ArduPlane/events.cpp``), component 190.

Time is the autopilot's: :meth:`SitlLink.sim_time_s` is the newest ``time_boot_ms`` heard plus
the wall time since, times the speed-up. Heartbeats go out every :data:`HEARTBEAT_PERIOD_SIM_S`
of that clock, since ArduPlane's failsafe timeout runs in sim time and a heartbeat paced by the
wall clock would be seconds of sim time apart at a high speed-up. :meth:`SitlLink.pump` reads
everything that arrived (call it continuously: a socket left unread holds old messages, and the
autopilot's view of the link does not wait for us).
"""

from __future__ import annotations

import math
import select
import socket
import time
from dataclasses import dataclass, field
from typing import Any

from protocol.frames import from_deg_e7
from protocol.mavlink_codec import MavlinkCodec, mavlink

__all__ = ["HEARTBEAT_PERIOD_SIM_S", "LinkClosedError", "SitlLink", "VehicleState"]

#: Sim seconds between our heartbeats (ArduPlane's GCS failsafe timeout is 5 s of sim time).
HEARTBEAT_PERIOD_SIM_S = 0.5
#: Our MAVLink identity: the ground station ArduPlane expects, as a mission planner component.
SOURCE_SYSTEM = 255
SOURCE_COMPONENT = mavlink.MAV_COMP_ID_MISSIONPLANNER
_GPS_IN_USE_TEXT = "is using GPS"


class LinkClosedError(ConnectionError):
    """The autopilot closed the connection (its process ended, or it dropped us)."""


@dataclass
class VehicleState:
    """What the autopilot (its component 1) said last; None until heard.

    Attributes:
        boot_ms: newest ``time_boot_ms``, sim milliseconds since the autopilot booted.
        mode: ``HEARTBEAT.custom_mode`` (ArduPlane's mode number).
        armed: the heartbeat's armed flag.
        rel_alt_m: ``GLOBAL_POSITION_INT.relative_alt``, metres above home.
        lat_deg: ``GLOBAL_POSITION_INT.lat``, degrees.
        lon_deg: ``GLOBAL_POSITION_INT.lon``, degrees.
        gps_in_use: the EKF navigates on GPS: the STATUSTEXT "... is using GPS", or an
            ``EKF_STATUS_REPORT`` with an absolute horizontal position outside constant-position
            mode (which also covers a text sent before we connected).
        acks: ``COMMAND_ACK`` results not yet consumed, command id -> result.
        texts: every STATUSTEXT, in order.
    """

    boot_ms: int | None = None
    mode: int | None = None
    armed: bool = False
    rel_alt_m: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    gps_in_use: bool = False
    acks: dict[int, int] = field(default_factory=dict)
    texts: list[str] = field(default_factory=list)

    def update(self, msg: Any) -> None:
        """Take one message from the autopilot into the state."""
        kind = msg.get_type()
        boot = getattr(msg, "time_boot_ms", None)
        if isinstance(boot, int) and (self.boot_ms is None or boot > self.boot_ms):
            self.boot_ms = boot
        if kind == "HEARTBEAT":
            self.mode = int(msg.custom_mode)
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "GLOBAL_POSITION_INT":
            self.rel_alt_m = msg.relative_alt / 1000.0
            self.lat_deg, self.lon_deg = from_deg_e7(msg.lat), from_deg_e7(msg.lon)
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
            self.texts.append(text.rstrip("\x00"))
            if _GPS_IN_USE_TEXT in text:
                self.gps_in_use = True
        elif kind == "EKF_STATUS_REPORT":
            if msg.flags & mavlink.EKF_POS_HORIZ_ABS and not msg.flags & mavlink.EKF_CONST_POS_MODE:
                self.gps_in_use = True
        elif kind == "COMMAND_ACK":
            self.acks[int(msg.command)] = int(msg.result)


class SitlLink:
    """A blocking TCP MAVLink connection to one autopilot (see the module docstring).

    Args:
        port: the SITL serial port's TCP port.
        sysid: the autopilot's system id (messages from other systems are ignored).
        speedup: the instance's ``--speedup``, for :meth:`sim_time_s`.
        host: where SITL listens.
        connect_timeout_s: wall seconds to keep retrying a refused connection.
    """

    def __init__(self, port: int, sysid: int, *, speedup: float, host: str = "127.0.0.1",
                 connect_timeout_s: float = 10.0) -> None:
        self.port = port
        self.sysid = sysid
        self.speedup = float(speedup)
        self.state = VehicleState()
        self.codec = MavlinkCodec(SOURCE_SYSTEM, SOURCE_COMPONENT)
        self._boot_rx_wall: float | None = None
        self._last_hb_sim: float | None = None
        self._last_hb_wall = -math.inf
        self.last_rx_wall = time.monotonic()
        deadline = time.monotonic() + connect_timeout_s
        while True:
            try:
                self.sock = socket.create_connection((host, port), timeout=1.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)

    # ------------------------------------------------------------------ receiving

    def pump(self, timeout_s: float) -> list[Any]:
        """Wait up to ``timeout_s`` for data, then read all there is.

        Returns:
            The autopilot's messages that arrived (its component 1), in order; each is also in
            :attr:`state`.

        Raises:
            LinkClosedError: the autopilot closed the connection.
        """
        readable, _, _ = select.select([self.sock], [], [], timeout_s)
        if not readable:
            return []
        taken: list[Any] = []
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                break
            except OSError as exc:
                raise LinkClosedError(f"TCP {self.port}: {exc}") from exc
            if not data:
                raise LinkClosedError(f"TCP {self.port}: the autopilot closed the connection")
            self.last_rx_wall = time.monotonic()
            for msg in self.codec.parse(data, datagram=False):
                if msg.get_srcSystem() != self.sysid or msg.get_srcComponent() != mavlink.MAV_COMP_ID_AUTOPILOT1:
                    continue
                before = self.state.boot_ms
                self.state.update(msg)
                if self.state.boot_ms != before:
                    self._boot_rx_wall = self.last_rx_wall
                taken.append(msg)
        return taken

    def sim_time_s(self) -> float | None:
        """The autopilot's clock now, sim seconds since its boot (None before any timestamp)."""
        if self.state.boot_ms is None or self._boot_rx_wall is None:
            return None
        return self.state.boot_ms / 1000.0 + (time.monotonic() - self._boot_rx_wall) * self.speedup

    # ------------------------------------------------------------------ sending

    def send(self, msg: Any) -> None:
        """Encode and send one message (blocks until the kernel took it)."""
        data = self.codec.encode(msg)
        self.sock.setblocking(True)
        try:
            self.sock.sendall(data)
        except OSError as exc:
            raise LinkClosedError(f"TCP {self.port}: {exc}") from exc
        finally:
            self.sock.setblocking(False)

    def heartbeat_if_due(self) -> bool:
        """Send our GCS heartbeat when :data:`HEARTBEAT_PERIOD_SIM_S` of sim time has passed."""
        now_sim = self.sim_time_s()
        if now_sim is not None:
            due = self._last_hb_sim is None or now_sim - self._last_hb_sim >= HEARTBEAT_PERIOD_SIM_S
        else:  # no timestamp yet: the same period in wall time at the nominal speed-up
            due = time.monotonic() - self._last_hb_wall >= HEARTBEAT_PERIOD_SIM_S / self.speedup
        if due:
            self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                        0, 0, mavlink.MAV_STATE_ACTIVE, 3))
            self._last_hb_sim, self._last_hb_wall = now_sim, time.monotonic()
        return due

    def command_long(self, command: int, *params: float) -> None:
        """``COMMAND_LONG`` to the autopilot (up to 7 parameters, the rest 0)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.state.acks.pop(command, None)
        self.send(mavlink.MAVLink_command_long_message(self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1, command, 0, *p))

    def command_int(self, command: int, frame: int, params: tuple[float, float, float, float],
                    x: int, y: int, z: float) -> None:
        """``COMMAND_INT`` to the autopilot (``x``/``y`` degE7, ``z`` in the frame's unit)."""
        self.state.acks.pop(command, None)
        self.send(mavlink.MAVLink_command_int_message(self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1, frame, command,
                                                      0, 0, *params, x, y, z))

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        """Ask for ``msg_id`` at ``rate_hz`` per sim second on this link."""
        self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz)

    def close(self) -> None:
        """Close the connection (the serial port then takes its next client)."""
        self.sock.close()
