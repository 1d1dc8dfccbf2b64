"""One bridged autopilot (sans-IO): its links, router, camera component and truth.

:class:`AutopilotBridge` is what ``sim-vehicle --autopilot URL`` runs per autopilot: bytes
from the autopilot's link and datagrams from ground stations go in, raw frames go out through
the writers the application gives it (``ap_write`` for the autopilot, ``udp.sendto`` for the
ground stations); it reads no clock (the caller passes the world time and, for peers, the
wall time).

- **Identity**: the autopilot's system id is learnt from its first ``HEARTBEAT`` (an
  autopilot type other than ``MAV_AUTOPILOT_INVALID``); its camera component is then that
  system, component 100 (``sim_vehicle.payload.camera``), with a codec of its own (signed with
  ``--signing-key`` if given).
- **Routing** (``sim_vehicle.bridge.router``): the autopilot, the camera and each ground
  station address are links; frames are forwarded as the bytes that arrived. Frames that do
  not parse (bad CRC, unknown message id, garbage) are dropped and counted (``ap_*`` and
  ``gcs_*`` counters): nothing is forwarded that the far end could not check.
- **Truth streams**: once the system id is known, the camera component asks the autopilot
  (``MAV_CMD_SET_MESSAGE_INTERVAL`` to component 1) for :data:`TRUTH_STREAMS`, again after a
  reconnection, and every :data:`REQUEST_RETRY_S` wall seconds while no ``SIM_STATE`` arrives,
  then with :data:`FALLBACK_STREAMS` too, at most :data:`REQUEST_ATTEMPTS` times per connection. The
  autopilot's answers are addressed to the camera, which ignores them. Rates set this way are
  the link's: a ground station on the same link that asks for other rates of ``ATTITUDE`` or
  ``GLOBAL_POSITION_INT`` changes them for both (the truth comes from ``SIM_STATE`` then).
- **Truth** (``sim_vehicle.bridge.truth``): the autopilot's messages (component 1) become
  samples; :meth:`AutopilotBridge.state_at` gives the state the world shows at a world time.
- **Mount** (a pointable scenario): ArduPilot's own mount is the gimbal manager. The newest
  ``GIMBAL_DEVICE_ATTITUDE_STATUS`` of component 1 (ArduPlane sends one for its mount,
  ``gimbal_device_id`` 1, yaw in the vehicle frame) is :attr:`AutopilotBridge.mount`:
  (pitch, yaw, yaw in the vehicle frame), rad, where the camera is to look; the fleet turns
  the world's gimbal toward it within the scenario's slew rate and tilt limit.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from protocol.endpoints import Endpoint, EndpointKind
from protocol.frames import GeoOrigin
from protocol.gimbal import GimbalRequestError, quaternion_pointing
from protocol.mavlink_codec import MavlinkCodec
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.bridge.router import AUTOPILOT, CAMERA, LinkId, Router
from sim_vehicle.bridge.truth import BootClock, TruthMapper, TruthSample, TruthTrack
from sim_vehicle.payload.camera import CAMERA_COMPID, CameraComponent, CameraCounters
from sim_vehicle.world import Detection

__all__ = ["FALLBACK_STREAMS", "MAX_PEERS", "REQUEST_ATTEMPTS", "REQUEST_RETRY_S", "TRUTH_STREAMS", "AutopilotBridge",
           "hello"]

#: Messages and rates (Hz of the autopilot's clock) the bridge asks the autopilot for first:
#: SITL's truth, ATTITUDE for its stamps, the demanded roll.
TRUTH_STREAMS = ((ml.MAVLINK_MSG_ID_SIM_STATE, 20.0), (ml.MAVLINK_MSG_ID_ATTITUDE, 20.0),
                 (ml.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, 10.0))
#: Asked for too when no SIM_STATE came after the first request (the other truth sources).
FALLBACK_STREAMS = ((ml.MAVLINK_MSG_ID_SIMSTATE, 20.0), (ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20.0))
#: Wall seconds between stream requests while no SITL truth arrives.
REQUEST_RETRY_S = 5.0
#: Stream requests per connection before giving up (the position fallback stays).
REQUEST_ATTEMPTS = 3
#: Ground-station addresses answered at once (least recently heard dropped first).
MAX_PEERS = 16
#: How far behind its newest truth the world shows an autopilot at least, s (two 20 Hz intervals).
TRUTH_DELAY_S = 0.1
_HELLO = MavlinkCodec(1, ml.MAV_COMP_ID_UDP_BRIDGE)


def hello() -> bytes:
    """A HEARTBEAT (onboard controller, system 1, component 240) that makes a UDP server answer us."""
    return _HELLO.encode(ml.MAVLink_heartbeat_message(ml.MAV_TYPE_ONBOARD_CONTROLLER, ml.MAV_AUTOPILOT_INVALID,
                                                      0, 0, ml.MAV_STATE_ACTIVE, 3))


class AutopilotBridge:
    """One external autopilot as the world's UAV ``index`` (module docstring).

    Args:
        index: the UAV's slot (0-based; its UDP endpoint is ``base_port + 10 * index``).
        endpoint: the ``--autopilot`` address.
        origin: the world's geodetic origin.
        tan_half_angle: tan of the camera cone's half angle.
        report_rate_hz: the camera's default report rate.
        outs: ``--out`` addresses, also ground-station links.
        key: the camera component's signing key (None: unsigned).
        phase: the camera schedule's phase (fraction of an interval).
    """

    def __init__(self, index: int, endpoint: Endpoint, origin: GeoOrigin, tan_half_angle: Callable[[], float],
                 report_rate_hz: float, *, outs: tuple[tuple[str, int], ...] = (), key: bytes | None = None,
                 phase: float = 0.0) -> None:
        self.index = index
        self.endpoint = endpoint
        self.stream = endpoint.kind is EndpointKind.TCP  # a byte stream: frames may be cut anywhere
        self._tan = tan_half_angle
        self._rate = report_rate_hz
        self._key = key
        self._phase = phase
        self.outs = list(outs)
        self.rx_ap = MavlinkCodec(255, 190)  # frame splitter only: no key, no target filter
        self.rx_gcs = MavlinkCodec(255, 190)
        self.router = Router()
        self.sysid: int | None = None
        self.autopilot_type: tuple[int, int] | None = None  # (MAV_AUTOPILOT, MAV_TYPE)
        self.camera: CameraComponent | None = None
        self._cam_tx: MavlinkCodec | None = None
        self._cam_rx: MavlinkCodec | None = None
        self.mapper = TruthMapper(origin, 1.0 / TRUTH_STREAMS[0][1])
        self.track = TruthTrack()
        #: The mount's newest pointing (pitch, yaw, yaw in the vehicle frame), rad; None: none heard.
        self.mount: tuple[float, float, bool] | None = None
        self.mount_updates = 0
        self.mount_rejected = 0
        self.clock = BootClock(TRUTH_DELAY_S)
        self.peers: OrderedDict[tuple[str, int], float] = OrderedDict()
        self.ap_write: Callable[[bytes], bool] | None = None  # False/None: not connected, frame lost
        self.udp: Any = None
        self.unix_clock: Callable[[], float] | None = None  # wall clock for signing timestamps
        self.world_s = 0.0
        #: A ground station has sent this vehicle an attitude setpoint (SET_ATTITUDE_TARGET to its system).
        self.gcs_setpoint_seen = False
        self.truth_wall_s = -math.inf  # wall time of the newest truth sample's arrival
        self._requests_left = REQUEST_ATTEMPTS
        self._next_request_wall = -math.inf
        self.stats = {"from_autopilot": 0, "to_autopilot": 0, "to_autopilot_lost": 0, "to_gcs": 0,
                      "connections": 0, "reboots": 0, "stream_requests": 0}
        self.how = {"interpolated": 0, "extrapolated": 0, "held": 0, "unknown": 0}

    # ---------------------------------------------------------------- links

    def links(self) -> list[LinkId]:
        """Every link a frame may go to: the autopilot, the camera, the peers, the ``--out`` addresses."""
        out: list[LinkId] = [AUTOPILOT, CAMERA, *self.peers]
        out += [o for o in self.outs if o not in self.peers]
        return out

    def connected(self, now_wall_s: float) -> None:
        """The autopilot's link (re)connected: ask for the truth streams again (once the sysid is known)."""
        self.stats["connections"] += 1
        if self.stream:  # a new byte stream: no partial frame of the old one is kept
            counters, self.rx_ap = self.rx_ap.counters, MavlinkCodec(255, 190)
            self.rx_ap.counters = counters
        self._requests_left = REQUEST_ATTEMPTS
        self._next_request_wall = -math.inf
        self.request_streams(now_wall_s)

    def _send(self, link: LinkId, frame: bytes, msg: Any) -> None:
        if link == AUTOPILOT:
            if self.ap_write is not None and self.ap_write(frame):
                self.stats["to_autopilot"] += 1
            else:
                self.stats["to_autopilot_lost"] += 1
        elif link == CAMERA:
            self._camera_in(frame, msg)
        elif self.udp is not None:
            self.udp.sendto(frame, link)
            self.stats["to_gcs"] += 1

    def _forward(self, msg: Any, src: LinkId) -> None:
        dests = self.router.route(msg, src, self.links())
        if dests:
            frame = bytes(msg.get_msgbuf())
            for link in dests:
                self._send(link, frame, msg)

    # ---------------------------------------------------------------- input

    def on_autopilot_bytes(self, data: bytes, world_s: float, now_wall_s: float | None = None) -> None:
        """Bytes from the autopilot's link (a TCP chunk or a UDP datagram) arriving at ``world_s``."""
        samples = self.track.samples
        for msg in self.rx_ap.parse(data, datagram=not self.stream):
            self.stats["from_autopilot"] += 1
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if self.sysid is None and msg.get_type() == "HEARTBEAT" and msg.autopilot != ml.MAV_AUTOPILOT_INVALID:
                self._identify(src[0], msg)
            if self.sysid is not None and src == (self.sysid, ml.MAV_COMP_ID_AUTOPILOT1):
                self._truth(msg, world_s)
            self._forward(msg, AUTOPILOT)
        if self.track.samples > samples and now_wall_s is not None:
            self.truth_wall_s = now_wall_s

    def on_gcs_datagram(self, data: bytes, addr: tuple[str, int], now_wall_s: float) -> None:
        """One datagram from a ground station at ``addr`` (UDP endpoint)."""
        msgs = self.rx_gcs.parse(data)
        if not msgs:
            return
        new_peer = addr not in self.peers
        if not new_peer:
            self.peers.move_to_end(addr)
        elif len(self.peers) >= MAX_PEERS:
            old, _ = self.peers.popitem(last=False)
            self.router.forget(old)
        self.peers[addr] = now_wall_s
        for msg in msgs:
            if (not self.gcs_setpoint_seen and msg.get_type() == "SET_ATTITUDE_TARGET"
                    and self.sysid is not None and msg.target_system == self.sysid):
                self.gcs_setpoint_seen = True
            self._forward(msg, addr)
        if new_peer and self.camera is not None:  # the camera introduces itself to a new ground station
            self.send_from_camera([self.camera.heartbeat()])

    def prune_peers(self, now_wall_s: float, timeout_s: float) -> None:
        """Forget peers silent for more than ``timeout_s`` wall seconds (0: never)."""
        while timeout_s > 0 and self.peers and next(iter(self.peers.values())) < now_wall_s - timeout_s:
            old, _ = self.peers.popitem(last=False)
            self.router.forget(old)

    def _identify(self, sysid: int, heartbeat: Any) -> None:
        self.sysid = sysid
        self.autopilot_type = (int(heartbeat.autopilot), int(heartbeat.type))
        self.camera = CameraComponent(sysid, self._tan, self._rate, phase=self._phase)
        self._cam_tx = MavlinkCodec(sysid, CAMERA_COMPID, key=self._key)
        self._cam_rx = MavlinkCodec(255, 190, own_system_id=sysid, key=self._key) if self._key else None
        self.send_from_camera([self.camera.heartbeat()])  # introduces itself (and its route) at once

    def _truth(self, msg: Any, world_s: float) -> None:
        if msg.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            self._mount(msg)
            return
        sample = self.mapper.feed(msg)
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and self.clock.observe(int(tb) * 1e-3, world_s):
            self.track.clear()  # the autopilot's clock went back: it rebooted
            self.stats["reboots"] += 1
        if sample is not None:
            self.track.add(sample)

    def _mount(self, msg: Any) -> None:
        """The autopilot's mount attitude (earth-stabilised; yaw from north or from the heading)."""
        try:
            yaw, pitch = quaternion_pointing(msg.q)
        except GimbalRequestError:
            self.mount_rejected += 1
            return
        flags = int(msg.flags)
        vehicle_frame = bool(flags & ml.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME) or not (
            flags & (ml.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME | ml.GIMBAL_DEVICE_FLAGS_YAW_LOCK))
        self.mount = (pitch, yaw, vehicle_frame)
        self.mount_updates += 1

    # ---------------------------------------------------------------- camera

    def _camera_in(self, frame: bytes, msg: Any) -> None:
        cam = self.camera
        if cam is None:
            return
        msgs = [msg] if self._cam_rx is None else self._cam_rx.parse(frame)  # signed: checked
        replies = [r for m in msgs for r in cam.handle(m, self.world_s)]
        if replies:
            self.send_from_camera(replies)

    def send_from_camera(self, msgs: list[Any], now_unix_s: float | None = None) -> None:
        """Encode ``msgs`` as the camera component and route them (to the GCS links and the autopilot)."""
        codec = self._cam_tx
        if codec is None:
            return
        if now_unix_s is None and codec.signing and self.unix_clock is not None:
            now_unix_s = self.unix_clock()  # signing timestamps follow the wall clock
        for m in msgs:
            codec.encode(m, now_unix_s)  # packs m: its header and bytes are the frame's
            self._forward(m, CAMERA)

    def camera_tick(self, world_s: float) -> bool:
        """Sim time ``world_s``: the camera's heartbeat if due; True when a tracking report is due."""
        self.world_s = world_s
        cam = self.camera
        if cam is None:
            return False
        if cam.heartbeat_due(world_s):
            self.send_from_camera([cam.heartbeat()])
        return cam.report_due(world_s)

    def report(self, det: Detection, origin: GeoOrigin) -> None:
        """CAMERA_TRACKING_GEO_STATUS for one detection, from the camera component."""
        if self.camera is not None:
            self.send_from_camera([self.camera.report(det, origin)])

    def request_streams(self, now_wall_s: float) -> None:
        """Ask the autopilot for :data:`TRUTH_STREAMS` when due (module docstring)."""
        if self.sysid is None or self._requests_left <= 0 or now_wall_s < self._next_request_wall:
            return
        if self._requests_left < REQUEST_ATTEMPTS and self.track.source == "SIM_STATE":
            return  # asked once on this connection, and the best truth arrives
        self._requests_left -= 1
        self._next_request_wall = now_wall_s + REQUEST_RETRY_S
        self.stats["stream_requests"] += 1
        streams = TRUTH_STREAMS + (FALLBACK_STREAMS if self._requests_left < REQUEST_ATTEMPTS - 1 else ())
        self.send_from_camera([ml.MAVLink_command_long_message(self.sysid, ml.MAV_COMP_ID_AUTOPILOT1,
                                                               ml.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 1e6 / hz,
                                                               0, 0, 0, 0, 0) for mid, hz in streams])

    # ---------------------------------------------------------------- truth

    def start_clock(self) -> None:
        """The world clock starts: map the autopilot's clock afresh from the frames arriving now on.

        Frames that waited in the socket while the start-up blocked (opening a Rerun sink can
        take seconds) would otherwise set the offset from a stale arrival time.
        """
        self.clock = BootClock(TRUTH_DELAY_S)

    def horizon(self, world_s: float) -> float | None:
        """The latest world time whose state :meth:`state_at` can interpolate (None: no truth yet)."""
        off, newest = self.clock.offset(world_s), self.track.newest_s
        return None if off is None or newest is None else newest - off + self.delay_s

    @property
    def delay_s(self) -> float:
        """How far behind its truth the world shows the autopilot, s.

        :data:`TRUTH_DELAY_S`, or 1.5 sample intervals of a slower source (ArduPilot's default
        1-4 Hz streams, before the stream requests take effect).
        """
        return max(TRUTH_DELAY_S, 1.5 * self.track.interval_s)

    def state_at(self, world_s: float) -> TruthSample | None:
        """The UAV's state the world shows at ``world_s`` (None: no truth yet); counted by how it was had."""
        boot = self.clock.boot_at(world_s, self.delay_s)
        got = None if boot is None else self.track.state_at(boot)
        if got is None:
            self.how["unknown"] += 1
            return None
        sample, how = got
        self.how[how] += 1
        return sample

    def counters(self) -> dict[str, int]:
        """Everything counted, for the ``stats`` line (integers only; the truth source is :attr:`track`'s)."""
        cam = self.camera.counters if self.camera is not None else CameraCounters()
        return {**self.stats,
                **{f"ap_{k}": v for k, v in self.rx_ap.counters.as_dict().items() if k != "frames_ok"},
                **{f"gcs_{k}": v for k, v in self.rx_gcs.counters.as_dict().items()},
                **self.router.counters.as_dict(), **cam.as_dict(),
                "truth_samples": self.track.samples, "truth_rejected": self.mapper.rejected,
                **{f"truth_{k}_ticks": v for k, v in self.how.items()}}
