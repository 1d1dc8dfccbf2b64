"""The world around external autopilots: one World, N bridged autopilots, one tick at a time.

:class:`BridgeFleet` is the ``sim-vehicle --autopilot`` counterpart of
:class:`sim_vehicle.fleet.SimFleet`: per physics tick it sets every UAV's state from its
autopilot's truth at that world time (:meth:`AutopilotBridge.state_at`; NaN until the first
sample: such a UAV sees nothing and takes no part in the separation), advances the clock
(:meth:`World.advance_external`; the target drives on as always, or with ``--target-start
engaged`` stands at its start until every vehicle has had a ground station's first attitude
setpoint: :attr:`AutopilotBridge.gcs_setpoint_seen`), measures the true
separation, lets each camera component report what its cone sees (one detection, one noise
draw, per camera that is due and sees the target), and writes the truth log and the Rerun
truth at the sample times. With a pointable scenario each camera's gimbal turns toward its
autopilot's own mount (:attr:`AutopilotBridge.mount`, ArduPilot's ``MNT1_*``), within the
scenario's slew rate and tilt limit. ``roll_cmd`` in the truth log is the autopilot's own demanded roll
(``NAV_CONTROLLER_OUTPUT.nav_roll``), NaN until it is heard.

No vehicle is simulated: no physics, no parameters, no MAVLink vehicle of its own; the
autopilots fly themselves and answer for themselves through the router.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from protocol.frames import GeoOrigin
from sim_vehicle.bridge.autopilot import AutopilotBridge
from sim_vehicle.config import SimConfig
from sim_vehicle.separation import SeparationMonitor
from sim_vehicle.truth_log import TruthLogWriter
from sim_vehicle.world import World

__all__ = ["PACE_SILENCE_S", "BridgeFleet"]

#: Wall seconds without truth after which an autopilot no longer paces the world.
PACE_SILENCE_S = 1.0

log = logging.getLogger(__name__)


class BridgeFleet:
    """World + one :class:`AutopilotBridge` per ``--autopilot``; ``tick()`` advances one physics step."""

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        sc = cfg.scenario
        n = len(cfg.autopilots)
        self.world = World(sc, seed=cfg.seed, n_uavs=n)
        self.origin = GeoOrigin(sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_m)
        self.bridges = [
            AutopilotBridge(i, ep, self.origin, self._tan_fov_of(i), sc.sensor.report_rate_hz, outs=cfg.outs,
                            key=cfg.signing_key, phase=(i * 0.6180339887) % 1.0)
            for i, ep in enumerate(cfg.autopilots)
        ]
        nan = np.full(n, math.nan)
        w = self.world
        w.east, w.north, w.altitude, w.roll, w.roll_cmd = nan.copy(), nan.copy(), nan.copy(), nan.copy(), nan.copy()
        self._ticks = 0
        self._sample_dt = sc.timing.sample_time_s
        self._next_sample = self._sample_dt
        self.truth: TruthLogWriter | None = None
        self.rerun: Any = None
        self.separation = SeparationMonitor(list(range(1, n + 1)))
        #: Times the world waited for an autopilot's truth (:meth:`horizon`).
        self.waits = 0
        self._mount_seen = [0] * n  # each autopilot's mount_updates the world's gimbal has taken

    def _tan_fov_of(self, index: int) -> Any:
        return lambda: float(self.world.tan_fov[index])

    @property
    def ticks(self) -> int:
        """Physics ticks run since sim time 0."""
        return self._ticks

    @property
    def sysids(self) -> list[int | None]:
        """Each autopilot's system id (None until its heartbeat)."""
        return [b.sysid for b in self.bridges]

    def start(self) -> None:
        """Sim time 0: the separation counts pairs by system id now; the Rerun truth starts."""
        self.separation = SeparationMonitor([b.sysid or b.index + 1 for b in self.bridges])
        for b in self.bridges:
            b.start_clock()
        self._set_states(0.0)
        self.separation.update(0.0, self.world.positions)
        if self.cfg.target_start == "engaged":
            self.world.hold_target()
        if self.rerun is not None:
            self.rerun.log_truth(self.world)
            urls = ", ".join(str(b.endpoint) for b in self.bridges)
            self.rerun.log_event(0.0, f"simulator started around {len(self.bridges)} autopilots ({urls}), "
                                      f"world seed {self.cfg.seed}")

    def _states(self, t_s: float) -> tuple[np.ndarray, ...]:
        n = len(self.bridges)
        e, nn, u, yaw, roll, cmd = (np.full(n, math.nan) for _ in range(6))
        for i, b in enumerate(self.bridges):
            s = b.state_at(t_s)
            if s is not None:
                e[i], nn[i], u[i], yaw[i], roll[i] = s.east, s.north, s.up, s.yaw, s.roll
            cmd[i] = b.mapper.roll_demand
        return e, nn, u, yaw, roll, cmd

    def _set_states(self, t_s: float) -> None:
        w = self.world
        w.east, w.north, w.altitude, w.yaw, w.roll, w.roll_cmd = self._states(t_s)

    def horizon(self, now_wall_s: float) -> float:
        """How far the world may run: no further than any autopilot's truth has come.

        So an autopilot whose clock runs slower than ``--speedup`` (a loaded machine) slows the
        world instead of being shown extrapolated and then frozen. One silent for more than
        :data:`PACE_SILENCE_S` wall seconds (or not heard yet) holds nothing back: it is shown
        held while the world and the others go on.
        """
        t = self.world.t_s
        limits = [h for b in self.bridges if b.truth_wall_s >= now_wall_s - PACE_SILENCE_S
                  and (h := b.horizon(t)) is not None]
        limit = min(limits, default=math.inf)
        if limit < t + self.world.dt_phys:
            self.waits += 1
        return limit

    def prune_peers(self, now_wall_s: float) -> None:
        """Forget ground stations silent for more than ``--peer-timeout`` wall seconds."""
        for b in self.bridges:
            b.prune_peers(now_wall_s, self.cfg.peer_timeout_s)

    def _point_gimbals(self) -> None:
        """A pointable scenario: each camera's gimbal turns toward its autopilot's newest mount attitude."""
        g = self.world.gimbals
        if g is None:
            return
        for i, b in enumerate(self.bridges):
            if b.mount is not None and b.mount_updates != self._mount_seen[i]:
                self._mount_seen[i] = b.mount_updates
                pitch, yaw, vehicle_frame = b.mount
                g.set_pointing(i, pitch, yaw, vehicle_frame=vehicle_frame)

    def tick(self) -> None:
        """One physics tick: truth -> world -> separation -> cameras -> truth log / Rerun."""
        w = self.world
        t = (self._ticks + 1) * w.dt_phys
        self._point_gimbals()
        w.advance_external(*self._states(t))
        self._ticks += 1
        if w.target_started_s is None and all(b.gcs_setpoint_seen for b in self.bridges):
            w.release_target()
            log.info("every vehicle has its first setpoint from a ground station: the target starts at t=%.2f s", t)
            if self.rerun is not None:
                self.rerun.log_event(t, "ground station engaged every vehicle: the target starts")
        limit = self.cfg.truth_duration_s
        if limit is None or t <= limit + 1e-9:
            self.separation.update(t, w.positions)
        due = np.array([b.camera_tick(t) for b in self.bridges], dtype=bool)
        if due.any():
            mask = due & w.visibility()
            if mask.any():
                for det in w.detections(mask):
                    self.bridges[det.uav_index].report(det, self.origin)
        if t + 1e-9 >= self._next_sample:
            if self.truth is not None and (limit is None or t <= limit + 1e-9):
                self.truth.write(w)
            if self.rerun is not None:
                self.rerun.log_truth(w)
        while self._next_sample <= t + 1e-9:
            self._next_sample += self._sample_dt
