"""The shared world: fleet kinematics, the moving target and the camera, on a sim clock.

Pure core (no sockets, no wall clock, no logging side effects). The MAVLink endpoints
(``sim_vehicle.fleet``) and the in-process experiments (``tools.experiment``) drive the very
same object: set each UAV's roll command, call :meth:`World.step`, read state and
detections.

Fleet state is held as arrays of shape (N,) so one physics tick steps every UAV in a
handful of numpy operations, whatever the fleet size (``docs/results/design-notes.md``).
Per-vehicle parameters (airspeed, altitude, roll limit, camera field of view) are arrays
too, because each vehicle's parameters can be changed over MAVLink.

The camera (``[sensor] gimbal``): with the paper's nadir sensor every camera looks straight
down and :meth:`World.visibility` is the cone of :func:`uavworld.visibility.visible`, as it
always was; with a pointable one each vehicle's gimbal (:mod:`sim_vehicle.payload.gimbal`)
steps toward its command every physics tick, and what a camera sees is
:func:`uavworld.camera.visible_pointed` about its actual pointing (the cone's half angle is
the vehicle's ``CAM_FOV_HALF_DEG``, the tilt, slew and range limits the scenario's).
:meth:`World.set_gimbal_roi` / :meth:`World.set_gimbal_angles` command a gimbal,
:meth:`World.pointing` reads where every camera looks.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim_vehicle.detection import Detection
from sim_vehicle.payload.gimbal import GimbalBank
from sim_vehicle.scenario import Scenario
from sim_vehicle.target import TargetRoute
from sim_vehicle.wind_estimate import WindEstimate
from uavworld.angles import wrap_pi
from uavworld.arrays import F64
from uavworld.camera import NADIR_PITCH, visible_pointed
from uavworld.dynamics import dubins_step, roll_autopilot_step
from uavworld.loiters import Airframe, start_loiter_centres
from uavworld.seeding import world_streams
from uavworld.visibility import visible

__all__ = ["Detection", "World"]


class World:
    """Fleet + target + buildings on one sim clock.

    Args:
        scenario: the scenario (its [[uavs]] give the start states).
        seed: world seed; the same scenario and seed always give the same run.
        n_uavs: fleet size; defaults to the scenario's UAV count. Extra UAVs beyond the
            scenario's list start on a ring around the area centre.
    """

    def __init__(self, scenario: Scenario, seed: int = 0, n_uavs: int | None = None,
                 roll_lag_s: float = 0.0, turn_gain: float = 1.0) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"world seed must be a non-negative integer, got {seed!r}")
        self.scenario = scenario
        self.seed = seed
        streams = world_streams(seed)
        route_rng = np.random.default_rng([scenario.target.route_seed, seed])
        self._detect_rng = streams["detect"]
        self.route = TargetRoute(scenario, route_rng)
        n = scenario.n_uavs if n_uavs is None else int(n_uavs)
        if n < 1:
            raise ValueError("a fleet needs at least one UAV")
        self.n = n
        v = scenario.vehicle
        starts = list(scenario.uavs)
        cx, cy = scenario.area.center
        for k in range(len(starts), n):  # ring start for fleets larger than the file's list
            ang = 2 * math.pi * k / n
            r = 0.3 * min(scenario.area.width_m, scenario.area.height_m)
            starts.append(type(starts[0])(cx + r * math.cos(ang), cy + r * math.sin(ang),
                                          math.degrees(ang) + 180.0))
        starts = starts[:n]
        self.east = np.array([s.x for s in starts], dtype=np.float64)
        self.north = np.array([s.y for s in starts], dtype=np.float64)
        self.yaw = np.radians([s.heading_deg for s in starts]).astype(np.float64)
        self.yaw = wrap_pi(self.yaw)
        self._starts = (self.east.copy(), self.north.copy(), self.yaw.copy())
        self._own_loiters: dict[float, list[tuple[float, float]]] = {}
        self.roll = np.zeros(n)
        self.roll_cmd = np.zeros(n)
        self.airspeed = np.full(n, v.airspeed_mps)
        self.altitude = np.full(n, v.altitude_m)
        self.roll_limit = np.full(n, math.radians(v.roll_limit_deg))
        self.roll_tau = np.full(n, v.roll_time_constant_s)
        self.roll_rate_limit = np.full(n, math.radians(v.roll_rate_limit_dps))
        self.tan_fov = np.full(n, scenario.sensor.tan_fov)
        self.noise_std_m = scenario.sensor.noise_std_m
        self.wind = (scenario.wind.east_mps, scenario.wind.north_mps)
        #: What each vehicle's autopilot believes the wind is (streamed as WIND; never the truth).
        self.wind_estimate = WindEstimate(self.wind, n, scenario.wind.estimate_noise_mps,
                                          scenario.wind.estimate_settle_s, streams["wind"])
        if not (math.isfinite(roll_lag_s) and roll_lag_s >= 0.0):
            raise ValueError(f"roll_lag_s must be >= 0, got {roll_lag_s!r}")
        #: Hidden roll lag (model mismatch): the command reaches the advertised first-order roll
        #: loop through a further first-order stage of this time constant, which the vehicle
        #: does not report (its RLL2SRV_TCONST stays the advertised one).
        self.roll_lag_s = float(roll_lag_s)
        if not (math.isfinite(turn_gain) and 0.0 < turn_gain <= 2.0):
            raise ValueError(f"turn_gain must be in (0, 2], got {turn_gain!r}")
        #: Hidden turn gain (model mismatch): the vehicles turn at ``turn_gain x g tan(roll) / v``
        #: (ArduPlane SITL's airframe turns at 0.69-0.75 of the coordinated rate, measured), which
        #: they do not report. 1: the paper's coordinated turn.
        self.turn_gain = float(turn_gain)
        self._roll_cmd_lagged = np.zeros(n)
        self.dt_phys = 1.0 / scenario.timing.physics_rate_hz
        self.t_s = 0.0
        #: Sim time at which the target's route started (None: held at its start, :meth:`hold_target`).
        self.target_started_s: float | None = 0.0
        self._ticks = 0
        self._prev_yaw = self.yaw.copy()
        self.yaw_rate = np.zeros(n)
        sensor = scenario.sensor
        #: True when the scenario's camera is on a pointable gimbal (``[sensor] gimbal``).
        self.pointable: bool = sensor.pointable
        #: The pointable gimbals (None for the nadir sensor: every camera looks straight down).
        self.gimbals: GimbalBank | None = (
            GimbalBank(n, sensor.max_tilt_rad, sensor.slew_rate_rad_s) if sensor.pointable else None)
        self.max_range_m = float(sensor.max_range_m)

    # ---------------------------------------------------------------- state access

    @property
    def positions(self) -> F64:
        """(N, 3) UAV positions, ENU metres (z = altitude above ground)."""
        return np.column_stack([self.east, self.north, self.altitude])

    @property
    def ground_velocity(self) -> F64:
        """(N, 2) ground velocity east/north, m/s."""
        return np.column_stack([
            self.airspeed * np.sin(self.yaw) + self.wind[0],
            self.airspeed * np.cos(self.yaw) + self.wind[1],
        ])

    def target_state(self) -> tuple[F64, F64]:
        """True target (position (2,), velocity (2,)) at the current sim time.

        While held (:meth:`hold_target`) the target stands at its route's start, velocity 0;
        released, it drives its route from the start, ``t_s - target_started_s`` along it.
        """
        t0 = self.target_started_s
        if t0 is None:
            pos, _ = self.route.state_at(0.0)
            return pos, np.zeros(2)
        return self.route.state_at(self.t_s - t0)

    def hold_target(self) -> None:
        """Keep the target standing at its start until :meth:`release_target`."""
        self.target_started_s = None

    def release_target(self) -> None:
        """The target starts its route now (no-op when it is not held)."""
        if self.target_started_s is None:
            self.target_started_s = self.t_s

    def pointing(self) -> F64:
        """(N, 2) each camera's actual earth-frame (yaw, pitch), rad; a nadir camera's is (0, -pi/2)."""
        if self.gimbals is None:
            return np.column_stack([np.zeros(self.n), np.full(self.n, NADIR_PITCH)])
        return self.gimbals.pointing()

    def visibility(self) -> NDArray[np.bool_]:
        """(N,) True where UAV i's camera sees the true target now (cone, range, no occlusion)."""
        tgt, _ = self.target_state()
        pos = self.positions
        mask = np.zeros(self.n, dtype=bool)
        g = self.gimbals
        for tf in np.unique(self.tan_fov):  # per-vehicle FOV parameter
            sel = self.tan_fov == tf
            if g is None:
                mask[sel] = visible(pos[sel], tgt[None, :], self.scenario.buildings, float(tf))
            else:
                mask[sel] = visible_pointed(pos[sel], g.yaw[sel], g.pitch[sel], tgt[None, :],
                                            self.scenario.buildings, math.atan(float(tf)), self.max_range_m)
        return mask

    def own_loiter_centres(self, radius_m: float) -> list[tuple[float, float]]:
        """Where each vehicle circles on its own from its start until a ground station engages it.

        :func:`uavworld.loiters.start_loiter_centres` of the start states, for loiter radius
        ``radius_m`` (signed as ``WP_LOITER_RAD``), the scenario's minimum separation as the
        gap between circles, inside the area, the approach flights checked with the fleet's
        airframe and the wind as they are when first asked; the live vehicles
        (:class:`sim_vehicle.vehicle.state.VehicleState`) and the in-process late join
        (:mod:`tools.closed_loop.acquisition`) both fly these. One (east, north) per UAV, m.
        """
        key = float(radius_m)
        if key not in self._own_loiters:
            a = self.scenario.area
            frame = Airframe(self.airspeed.copy(), self.roll_limit.copy(), self.roll_tau.copy(),
                             self.roll_rate_limit.copy(), self.wind)
            self._own_loiters[key] = start_loiter_centres(
                *self._starts, key, self.scenario.vehicle.min_separation_m, (a.x_min, a.y_min, a.x_max, a.y_max),
                frame)
        return list(self._own_loiters[key])

    # ---------------------------------------------------------------- commands and time

    def set_roll_command(self, index: int, roll_rad: float) -> None:
        """Roll the autopilot tracks for UAV ``index`` (clamped to its roll limit)."""
        lim = self.roll_limit[index]
        self.roll_cmd[index] = min(lim, max(-lim, float(roll_rad)))

    def set_roll_commands(self, roll_rad: F64) -> None:
        """Roll commands for the whole fleet, (N,) radians (clamped)."""
        self.roll_cmd[:] = np.clip(np.asarray(roll_rad, dtype=np.float64), -self.roll_limit, self.roll_limit)

    def set_gimbal_roi(self, index: int, xyz: tuple[float, float, float] | None) -> None:
        """UAV ``index``'s gimbal looks at the point ``xyz`` (local ENU, z above ground); None: straight down.

        The gimbal turns toward it within its slew rate, tracking it as the aircraft moves,
        as nearly as its tilt limit allows. Ignored by a nadir camera (a fixed gimbal: its
        pointing stays straight down). A non-finite point raises :class:`ValueError`.
        """
        if self.gimbals is not None:
            self.gimbals.set_roi(index, xyz)

    def set_gimbal_angles(self, index: int, yaw_rad: float, pitch_rad: float) -> None:
        """UAV ``index``'s gimbal points at earth-frame (``yaw_rad`` from north, ``pitch_rad``).

        The pitch is clamped to the tilt limit (``-pi/2 .. -pi/2 + max_tilt``); ignored by a
        nadir camera. Non-finite angles raise :class:`ValueError`.
        """
        if self.gimbals is not None:
            self.gimbals.set_angles(index, yaw_rad, pitch_rad)

    def tick(self) -> None:
        """One physics tick (1/physics_rate_hz): roll autopilot, exact Dubins ZOH, then the gimbals."""
        dt = self.dt_phys
        if self.roll_lag_s > 0.0:
            a = math.exp(-dt / self.roll_lag_s)
            self._roll_cmd_lagged = self.roll_cmd + (self._roll_cmd_lagged - self.roll_cmd) * a
            cmd = self._roll_cmd_lagged
        else:
            cmd = self.roll_cmd
        self.roll = roll_autopilot_step(
            self.roll, cmd, dt, self.roll_tau, self.roll_rate_limit, self.roll_limit
        )
        self._prev_yaw = self.yaw
        # the turn gain as the roll whose coordinated turn it is (1: the roll itself, bit for bit)
        turning = self.roll if self.turn_gain == 1.0 else np.arctan(self.turn_gain * np.tan(self.roll))
        self.east, self.north, self.yaw = dubins_step(
            self.east, self.north, self.yaw, turning, self.airspeed, dt, self.wind[0], self.wind[1]
        )
        self.yaw_rate = wrap_pi(self.yaw - self._prev_yaw) / dt
        if self.gimbals is not None:
            self.gimbals.step(dt, self.positions, self.yaw)
        self._ticks += 1
        self.t_s = self._ticks * dt
        self.wind_estimate.advance(self.t_s)

    def advance_external(self, east: F64, north: F64, altitude: F64, yaw: F64, roll: F64,
                         roll_cmd: F64) -> None:
        """One physics tick whose UAV states are given: external autopilots fly them.

        ``sim-vehicle --autopilot`` (``sim_vehicle.bridge``) sets each UAV's state from its
        autopilot's truth (NaN where not known yet: such a UAV sees nothing); the clock and
        the wind estimate advance as in :meth:`tick`. :meth:`tick` is untouched by this.
        """
        self._prev_yaw = self.yaw
        self.east, self.north = np.array(east, dtype=np.float64), np.array(north, dtype=np.float64)
        self.altitude, self.roll = np.array(altitude, dtype=np.float64), np.array(roll, dtype=np.float64)
        self.yaw = np.array(yaw, dtype=np.float64)
        self.roll_cmd = np.array(roll_cmd, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            self.yaw_rate = wrap_pi(self.yaw - self._prev_yaw) / self.dt_phys
        if self.gimbals is not None:  # an unknown state (NaN) leaves the gimbal where it is
            self.gimbals.step(self.dt_phys, self.positions, self.yaw)
        self._ticks += 1
        self.t_s = self._ticks * self.dt_phys
        self.wind_estimate.advance(self.t_s)

    def step(self, duration_s: float) -> None:
        """Advance by ``duration_s`` of sim time (a whole number of physics ticks)."""
        n_ticks = int(round(duration_s / self.dt_phys))
        for _ in range(n_ticks):
            self.tick()

    # ---------------------------------------------------------------- camera

    def detections(self, mask: NDArray[np.bool_] | None = None) -> list[Detection]:
        """Noisy geolocated detections from every UAV that sees the target now.

        Args:
            mask: optional (N,) visibility mask already computed for this instant.
        """
        vis = self.visibility() if mask is None else mask
        if not vis.any():
            return []
        tgt, vel = self.target_state()
        out = []
        sigma = self.noise_std_m
        vel_sigma = max(0.5, sigma / 5.0)
        for i in np.nonzero(vis)[0]:
            noise = self._detect_rng.normal(0.0, sigma, size=2) if sigma > 0 else np.zeros(2)
            vnoise = self._detect_rng.normal(0.0, vel_sigma, size=2)
            d = float(math.sqrt((self.east[i] - tgt[0]) ** 2 + (self.north[i] - tgt[1]) ** 2 + self.altitude[i] ** 2))
            out.append(Detection(int(i), self.t_s, tgt + noise, vel + vnoise, sigma, vel_sigma, d))
        return out
