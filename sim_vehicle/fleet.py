"""The simulated fleet's core: one World, N vehicles, their codecs and peers, one tick at a time.

:class:`SimFleet` is driven by the ``sim-vehicle`` loop (``sim_vehicle.app``): datagrams in
(:meth:`SimFleet.on_datagram`), one physics tick (:meth:`SimFleet.tick`: nav -> physics ->
telemetry -> camera -> truth log), encoded frames out through each vehicle's transport (any
object with ``sendto(data, addr)``). It reads no clock except the wall time it stamps on
peers (``--peer-timeout`` is a transport matter) and MAVLink signing timestamps, which
follow the wall clock as the signing spec requires; everything else is sim time.

Truth log rows (``--truth-log``) are written at t = Ts, 2 Ts, ... (Ts = the scenario's
``timing.sample_time_s``) up to the end of the run, or up to ``truth_duration_s``
(``--truth-duration``) when that comes first: exactly ``duration / Ts`` rows for
``duration`` seconds, each the state after one sample step (the ``tools.experiment``
convention; t = 0 is only the start). The Rerun truth recording is not cut.

Lockstep (``--lockstep``; ``protocol.lockstep``, ``sim_vehicle.lockstep_gate``): releases are
taken out of the stream before the vehicle sees them; :meth:`SimFleet.lockstep_target` says how
far the world may run, :meth:`SimFleet.tick` sends the owed ACKs after that tick's telemetry,
camera reports and due link frames. Not in lockstep, a release is answered DENIED. Releases,
ACKs and the wall-clock held notices (:meth:`SimFleet.send_held`) bypass the link impairments
(so they consume no link draws) but respect ``--link-outage``.

Links (``--link``, ``--link-outage``; :mod:`sim_vehicle.impairments`): sent frames are encoded (sequence number
assigned), submitted to the vehicle's down channel at the current sim time and sent when due
(checked in :meth:`SimFleet.send` and every tick) to the destinations current then. Datagrams are
parsed on arrival (codec counters, peers); each message but a release goes through the up
channel and is handled when due. Frames due while the vehicle is silent are lost. In lockstep
the links are clean until the world's first tick (the bring-up hold; why: :mod:`sim_vehicle.impairments`).
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from protocol.frames import GeoOrigin
from protocol.gimbal import GIMBAL_COMPID, device_heartbeat
from protocol.lockstep import HELD_TEXT, parse_release
from protocol.mavlink_codec import MavlinkCodec
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.config import SimConfig
from sim_vehicle.impairments import FleetLinks, ImpairedChannel
from sim_vehicle.lockstep_gate import LockstepGate, release_ack
from sim_vehicle.payload.camera import CAMERA_COMPID, CameraComponent
from sim_vehicle.payload.gimbal_device import GimbalDevice
from sim_vehicle.peers import MAX_PEERS, Peers, destinations, note_peer, numeric_host, prune
from sim_vehicle.separation import SeparationMonitor
from sim_vehicle.truth_log import TruthLogWriter
from sim_vehicle.vehicle.plane import Vehicle
from sim_vehicle.vehicle.state import statustext
from sim_vehicle.vehicle.telemetry import MSG_HEARTBEAT, FleetSnapshot, fleet_snapshot
from sim_vehicle.world import World
from uavworld.guidance import FleetNav, roll_commands
from uavworld.seeding import world_streams

__all__ = ["MAX_PEERS", "SimFleet"]

log = logging.getLogger(__name__)


class SimFleet:
    """World + vehicles + codecs + peers; ``tick()`` advances one physics step."""

    def __init__(self, cfg: SimConfig, boot_unix_s: float) -> None:
        self.cfg = cfg
        sc = cfg.scenario
        self.world = World(sc, seed=cfg.seed, n_uavs=cfg.count, roll_lag_s=cfg.roll_lag_s)
        self.nav = FleetNav(cfg.count)
        self.origin = GeoOrigin(sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_m)
        self.codecs = [MavlinkCodec(i + 1, 1, own_system_id=i + 1, key=cfg.signing_key)
                       for i in range(cfg.count)]
        # SIM_SPEEDUP of a lockstep run at --speedup 0 (no pace cap) reads 1, not 0.
        self.vehicles = [
            Vehicle(i, self.world, self.nav, self.origin, self.snapshot, boot_unix_s=boot_unix_s,
                    speedup=cfg.speedup or 1.0, param_overrides=cfg.params,
                    rx_counters=self.codecs[i].counters, legacy_camera_report=cfg.legacy_camera_report)
            for i in range(cfg.count)
        ]
        # Each vehicle's camera: component 100 of its system, with a codec (sequence numbers,
        # signing stream) of its own, as a separate MAVLink component has.
        self.cameras = [CameraComponent(i + 1, self._tan_fov_of(i), sc.sensor.report_rate_hz,
                                        phase=(i * 0.6180339887) % 1.0,
                                        gimbal_device_id=GIMBAL_COMPID if sc.sensor.pointable else 0)
                        for i in range(cfg.count)]
        self.camera_codecs = [MavlinkCodec(i + 1, CAMERA_COMPID, key=cfg.signing_key) for i in range(cfg.count)]
        self.camera_tx_frames = [0] * cfg.count
        # Each vehicle's gimbal device: component 154, a codec of its own (its manager is the autopilot's).
        self.gimbals = [GimbalDevice(i + 1, i, self.world.gimbals, v.gimbal.limits, self._vehicle_yaw_of(i),
                                     phase=v.schedule.phase) for i, v in enumerate(self.vehicles)]
        self.gimbal_codecs = [MavlinkCodec(i + 1, GIMBAL_COMPID, key=cfg.signing_key) for i in range(cfg.count)]
        self.gimbal_tx_frames = [0] * cfg.count
        self.transports: list[Any] = [None] * cfg.count
        # peer address -> wall time (monotonic s) of its last valid frame, least recent first
        self.peers: list[Peers] = [OrderedDict() for _ in range(cfg.count)]
        # numeric addresses, so a --out that also talks back is recognised as the same peer
        self.outs = [(numeric_host(h), p) for h, p in cfg.outs]
        self.nav_every = max(1, int(round(sc.timing.physics_rate_hz / cfg.nav_rate_hz)))
        self._ticks = 0
        self._snap: FleetSnapshot | None = None
        self._snap_tick = -1
        self._prev_roll = self.world.roll.copy()
        self._sample_dt = sc.timing.sample_time_s
        # Truth rows at t = Ts, 2 Ts, ..., duration (the tools.experiment convention: exactly
        # duration / Ts rows, each the state after one sample step; t = 0 is only the start).
        self._next_sample = self._sample_dt
        self.truth: TruthLogWriter | None = None
        self.rerun: Any = None  # sim_vehicle.rerun_truth.TruthRecorder when --rerun is given
        self.tx_frames = [0] * cfg.count
        self._was_silent = [False] * cfg.count
        self.gate = LockstepGate(cfg.count)
        self.releases_denied = [0] * cfg.count
        self.links = FleetLinks(cfg.links, cfg.link_outages, cfg.count, world_streams(cfg.seed)["link"])
        self._impaired = self.links.any
        #: True closest approach of every pair over the truth window (``sim_vehicle.separation``).
        self.separation = SeparationMonitor(list(range(1, cfg.count + 1)))

    # ---------------------------------------------------------------- state

    def _tan_fov_of(self, index: int) -> Callable[[], float]:
        return lambda: float(self.world.tan_fov[index])

    def _vehicle_yaw_of(self, index: int) -> Callable[[], tuple[float, float]]:
        return lambda: (float(self.world.yaw[index]), float(self.world.yaw_rate[index]))

    def snapshot(self) -> FleetSnapshot:
        """The fleet snapshot of the current tick (computed at most once per tick)."""
        if self._snap is None or self._snap_tick != self._ticks:
            self._snap = fleet_snapshot(self.world, self.origin, self._prev_roll)
            self._snap_tick = self._ticks
        return self._snap

    @property
    def ticks(self) -> int:
        """Physics ticks run since sim time 0."""
        return self._ticks

    def counters(self, index: int) -> dict[str, int]:
        """SimFleet-level counters of vehicle ``index`` for the ``stats`` line."""
        out = {"tx_frames": self.tx_frames[index], "camera_tx_frames": self.camera_tx_frames[index],
               **self.cameras[index].counters.as_dict(), **self.links.counters(index)}
        if self.world.pointable:
            out.update(self.vehicles[index].gimbal.stats(self.gimbal_tx_frames[index], self.links.gimbal_down[index]))
        if self.cfg.lockstep:
            out.update(releases=self.gate.releases[index], release_acks=self.gate.acks[index])
        else:
            out["releases_denied"] = self.releases_denied[index]
        return out

    # ---------------------------------------------------------------- I/O

    def on_datagram(self, index: int, data: bytes, addr: tuple[str, int]) -> None:
        """One datagram from ``addr`` arrived at vehicle ``index``'s socket (module docstring).

        Dropped while the vehicle is silent. Its valid frames register the peer; a lockstep
        release is answered here, every other message goes through the up channel (or
        straight to the vehicle over a perfect link) and its replies are sent.
        """
        t = self.world.t_s
        if self.links.silent(index, t):
            return
        msgs = self.codecs[index].parse(data)
        if not msgs:
            return
        new_peer = note_peer(self.peers[index], addr, time.monotonic())
        up = None if self._bringup_hold() else self.links.up[index]
        batch: list[Any] = []
        for m in msgs:
            rel = parse_release(m) if m.get_type() == "COMMAND_LONG" else None
            if rel is None:
                if up is not None:
                    up.submit(t, m)
                else:
                    batch.append(m)
                continue
            # what came before the release in this datagram (and is due) is handled before it
            if up is not None:
                batch = up.due(t)
            self._handle(index, batch, t, new_peer)
            batch, new_peer = [], False
            src = (m.get_srcSystem(), m.get_srcComponent())
            if not self.cfg.lockstep:
                self.releases_denied[index] += 1
                self.send(index, [release_ack(ml.MAV_RESULT_DENIED, 0, *src)], impaired=False)
            elif self.gate.release(index, rel, src, self._ticks):
                self.send(index, [release_ack(ml.MAV_RESULT_ACCEPTED, self._ticks, *src)],
                          impaired=False)
        if up is not None:
            batch = up.due(t)
        self._handle(index, batch, t, new_peer)

    def _bringup_hold(self) -> bool:
        """Lockstep before the world's first tick: links clean (why: :mod:`sim_vehicle.impairments`)."""
        return self.cfg.lockstep and self._ticks == 0

    def _handle(self, index: int, msgs: list[Any], t: float, new_peer: bool) -> None:
        """The vehicle handles ``msgs`` (arrived, or due from its up channel) at sim time ``t``."""
        v = self.vehicles[index]
        cam = self.cameras[index]
        mode_before = v.mode
        out: list[Any] = []
        cam_out: list[Any] = []
        gimbal_out: list[Any] = []
        for m in msgs:
            tc = getattr(m, "target_component", 0)
            if tc not in (CAMERA_COMPID, GIMBAL_COMPID):
                out += v.handle(m, t)
            if tc in (0, CAMERA_COMPID):
                cam_out += cam.handle(m, t)
            if tc in (0, GIMBAL_COMPID):
                gimbal_out += self.gimbals[index].handle(m, t)
        # Besides the 1 Hz stream, a HEARTBEAT goes out at once to a newly heard peer and after
        # a mode change, so a ground station identifies the vehicle and sees its new mode
        # without waiting up to a second of sim time (extra heartbeats are harmless to GCSs).
        if new_peer or v.mode != mode_before:
            hb = v.build_message(MSG_HEARTBEAT, t)
            if hb is not None:
                out.append(hb)
        if new_peer:  # the camera introduces itself at once too
            cam_out.append(cam.heartbeat())
        if out:
            self.send(index, out)
        if cam_out:
            self.send_camera(index, cam_out)
        if gimbal_out:
            self.send_gimbal(index, gimbal_out)

    def prune_peers(self, now_wall_s: float) -> None:
        """Forget peers silent for more than ``--peer-timeout`` wall seconds (0: never)."""
        timeout = self.cfg.peer_timeout_s
        if timeout <= 0:
            return
        for peers in self.peers:
            prune(peers, now_wall_s - timeout)

    def has_destinations(self, index: int) -> bool:
        """True when vehicle ``index`` has anyone to send to (a peer heard, or an ``--out``)."""
        return bool(self.peers[index]) or bool(self.outs)

    def _destinations(self, index: int) -> list[tuple[str, int]]:
        return destinations(self.peers[index], self.outs)

    def send(self, index: int, msgs: list[Any], *, impaired: bool = True) -> None:
        """Encode ``msgs`` once and send them to every peer and ``--out`` address of ``index``.

        They go through the vehicle's impaired down channel, if it has one, unless
        ``impaired`` is False; nothing is sent while the vehicle is silent.
        """
        self.tx_frames[index] += self._send_from(index, msgs, self.codecs[index], self.links.down[index], impaired)

    def send_camera(self, index: int, msgs: list[Any]) -> None:
        """Send ``msgs`` from vehicle ``index``'s camera component (its codec, its down channel)."""
        self.camera_tx_frames[index] += self._send_from(index, msgs, self.camera_codecs[index],
                                                        self.links.camera_down[index], True)

    def send_gimbal(self, index: int, msgs: list[Any]) -> None:
        """Send ``msgs`` from vehicle ``index``'s gimbal device (its codec, its down channel)."""
        self.gimbal_tx_frames[index] += self._send_from(index, msgs, self.gimbal_codecs[index],
                                                        self.links.gimbal_down[index], True)

    def _send_from(self, index: int, msgs: list[Any], codec: MavlinkCodec,
                   channel: ImpairedChannel[bytes] | None, impaired: bool) -> int:
        """Encode and send (or submit to ``channel``) one component's ``msgs``; returns how many."""
        tr = self.transports[index]
        t = self.world.t_s
        if tr is None or not msgs or self.links.silent(index, t):
            return 0
        dests = self._destinations(index)
        if not dests:
            return 0
        now = time.time() if codec.signing else None
        down = channel if impaired and not self._bringup_hold() else None
        for m in msgs:
            buf = codec.encode(m, now)
            if down is not None:
                down.submit(t, buf)
            else:
                for d in dests:
                    tr.sendto(buf, d)
        if down is not None:
            self._flush_channel(index, down, t)
        return len(msgs)

    def _flush_down(self, index: int, t: float) -> None:
        """Send the frames of ``index``'s down channels (autopilot, camera) due at ``t``."""
        for channel in (self.links.down[index], self.links.camera_down[index], self.links.gimbal_down[index]):
            if channel is not None and channel.pending:
                self._flush_channel(index, channel, t)

    def _flush_channel(self, index: int, channel: ImpairedChannel[bytes], t: float) -> None:
        """Send the frames of one down channel due at ``t`` (lost while the vehicle is silent)."""
        frames = channel.due(t)
        tr = self.transports[index]
        if not frames or tr is None or self.links.silent(index, t):
            return
        dests = self._destinations(index)
        for buf in frames:
            for d in dests:
                tr.sendto(buf, d)

    def _deliver_up(self, t: float) -> None:
        """Messages of the up channels due at ``t`` are handled (lost while silent)."""
        for i, up in enumerate(self.links.up):
            if up is None or not up.pending:
                continue
            msgs = up.due(t)
            if msgs and not self.links.silent(i, t):
                self._handle(i, msgs, t, False)

    # ---------------------------------------------------------------- lockstep

    def lockstep_target(self) -> int:
        """Ticks the world may reach now; at or below :attr:`ticks` the world is held.

        The smallest released horizon over the vehicles holding it (``sim_vehicle.lockstep_gate``).
        """
        t = self.world.t_s
        silent = [self.links.silent(i, t) for i in range(self.cfg.count)]
        return self.gate.target(self._ticks, silent)

    def _send_acks(self) -> None:
        t = self.world.t_s
        for i in range(self.cfg.count):
            if not self.gate.pending(i):
                continue
            silent = self.links.silent(i, t)
            for p in self.gate.reached(i, self._ticks, silent):
                self.send(i, [release_ack(ml.MAV_RESULT_ACCEPTED, self._ticks, p.target_system,
                                          p.target_component)], impaired=False)

    def send_held(self, notice: bool) -> None:
        """Send the held notices: every vehicle's, camera's (and pointable gimbal's) HEARTBEAT, ``notice`` a STATUSTEXT.

        Called while the lockstep clock is held, timed by the loop's wall clock. The
        STATUSTEXT (NOTICE) starts with ``HELD_TEXT``. Both bypass the impairments (module
        docstring).
        """
        t = self.world.t_s
        text = statustext(ml.MAV_SEVERITY_NOTICE, f"{HELD_TEXT} at t={t:.1f} s, no release")
        for i, v in enumerate(self.vehicles):
            hb = v.build_message(MSG_HEARTBEAT, t)
            msgs = [m for m in (hb, text if notice else None) if m is not None]
            self.send(i, msgs, impaired=False)
            self.camera_tx_frames[i] += self._send_from(i, [self.cameras[i].heartbeat()], self.camera_codecs[i],
                                                        None, False)
            if self.world.pointable:
                self.gimbal_tx_frames[i] += self._send_from(i, [device_heartbeat()], self.gimbal_codecs[i], None, False)

    # ---------------------------------------------------------------- time

    def start(self) -> None:
        """Sim time 0: boot messages; the Rerun truth recording starts here too."""
        for i, v in enumerate(self.vehicles):
            self.send(i, v.boot_messages())
        self.separation.update(0.0, self.world.positions)
        if self.rerun is not None:
            self.rerun.log_truth(self.world)
            self.rerun.log_event(0.0, f"simulator started: {self.cfg.count} vehicles, world seed "
                                      f"{self.cfg.seed}{', lockstep' if self.cfg.lockstep else ''}")

    def _log_outages(self, t: float) -> None:
        """A simulated link outage starting or ending, as an event of the truth recording."""
        for i in range(self.cfg.count):
            now = self.links.silent(i, t)
            if now != self._was_silent[i] and self.rerun is not None:
                self.rerun.log_event(t, f"uav{i + 1}: link outage {'begins' if now else 'ends'}",
                                     "WARN" if now else "INFO")
            self._was_silent[i] = now

    def _sample(self) -> None:
        t = self.world.t_s
        if t + 1e-9 >= self._next_sample:
            limit = self.cfg.truth_duration_s
            if self.truth is not None and (limit is None or t <= limit + 1e-9):
                self.truth.write(self.world)
            if self.rerun is not None:
                self.rerun.log_truth(self.world)
        while self._next_sample <= t + 1e-9:
            self._next_sample += self._sample_dt

    def tick(self) -> None:
        """Advance the world one physics tick and do what is due in it.

        Order: due uplink -> (nav) -> physics -> telemetry -> camera -> truth log -> due
        downlink -> lockstep ACKs.
        """
        w = self.world
        if self._impaired:
            self._deliver_up(w.t_s)
        if self._ticks % self.nav_every == 0:
            t = w.t_s
            for i, v in enumerate(self.vehicles):
                out = v.nav_update(t)
                if out:
                    self.send(i, out)
            w.set_roll_commands(roll_commands(self.nav, w.east, w.north, w.yaw, w.airspeed, w.roll_limit))
        self._prev_roll = w.roll
        w.tick()
        self._ticks += 1
        t = w.t_s
        if self.cfg.truth_duration_s is None or t <= self.cfg.truth_duration_s + 1e-9:
            self.separation.update(t, w.positions)
        due_cam = []
        legacy_due = np.zeros(w.n, dtype=bool)
        component_due = np.zeros(w.n, dtype=bool)
        for i, v in enumerate(self.vehicles):
            if self.has_destinations(i):
                out = v.telemetry(t)
                if out:
                    self.send(i, out)
                out = self.gimbals[i].telemetry(t)
                if out:
                    self.send_gimbal(i, out)
            else:
                v.schedule.due(t)
                v.gimbal.schedule.due(t)
                self.gimbals[i].schedule.due(t)
            cam = self.cameras[i]
            if cam.heartbeat_due(t):
                self.send_camera(i, [cam.heartbeat()])
            legacy_due[i] = v.camera_due(t)
            component_due[i] = cam.report_due(t)
            if legacy_due[i] or component_due[i]:
                due_cam.append(i)
        if due_cam:  # one detection (one noise draw) per camera that sees, whoever reports it
            mask = np.zeros(w.n, dtype=bool)
            mask[due_cam] = True
            mask &= w.visibility()
            if mask.any():
                for det in w.detections(mask):
                    i = det.uav_index
                    if legacy_due[i]:
                        self.send(i, [self.vehicles[i].camera_report(det)])
                    if component_due[i]:
                        self.send_camera(i, [self.cameras[i].report(det, self.origin)])
        if self.links.outages:
            self._log_outages(w.t_s)
        self._sample()
        if self._impaired:
            for i in range(self.cfg.count):
                self._flush_down(i, t)
        if self.cfg.lockstep:
            self._send_acks()
