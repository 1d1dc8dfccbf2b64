"""What the ground station knows about one vehicle: :class:`VehicleTrack` (pure record).

Filled by :class:`gcs_planner.fleet.known_fleet.KnownFleet` from the vehicle's messages and by the link's
bring-up (parameters read by name); read by :mod:`gcs_planner.fleet.vehicle_prediction`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from gcs_planner.fleet.vehicle_clock import VehicleClock
from gcs_planner.fleet.wind import WindFilter
from protocol.arduplane import GUIDED_TIMEOUT_S, LOITER_RADIUS_M

__all__ = ["MAX_EXTRAPOLATION_S", "VehicleTrack"]

#: Extrapolate reported states at most this far (s of sim time) to a common instant.
MAX_EXTRAPOLATION_S = 1.0


@dataclass
class VehicleTrack:
    """Everything the ground station knows about one vehicle (mutable, owned by KnownFleet)."""

    sysid: int
    clock: VehicleClock = field(default_factory=VehicleClock)
    last_rx_wall: float = -math.inf
    #: the latest sim time the vehicle reported (SYSTEM_TIME / ATTITUDE / GLOBAL_POSITION_INT
    #: time_boot_ms): stamps its untimestamped reports (fixes, WIND) and, in lockstep, measures
    #: its silence in sim time
    rx_sim_s: float | None = None
    # parameters read from the vehicle
    airspeed_mps: float | None = None
    roll_limit_rad: float | None = None
    tan_fov: float | None = None
    roll_tau_s: float | None = None  # optional: only for latency compensation
    roll_rate_rps: float | None = None
    # the camera's gimbal: the map's sensor until GIMBAL_MANAGER_INFORMATION says otherwise
    # (gcs_planner.link.gimbal); has_camera False: no camera component answered
    pointable: bool = False
    max_tilt_rad: float = 0.0
    max_range_m: float = math.inf
    has_camera: bool = True
    # the camera's actual earth-frame pointing (GIMBAL_DEVICE_ATTITUDE_STATUS), rad; wall time
    cam_yaw_rad: float | None = None
    cam_pitch_rad: float | None = None
    cam_t_s: float | None = None
    # ArduPlane's GUIDED fallback (GUID_TIMEOUT, WP_LOITER_RAD): protocol.arduplane's defaults until read
    guided_timeout_s: float = GUIDED_TIMEOUT_S
    loiter_radius_m: float = LOITER_RADIUS_M
    # the roll setpoints sent lately: (sim time stamped on it, roll rad)
    setpoints: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=256))
    # cache of vehicle_prediction.lost_path(): (key, times (K,), states (K, 3)); only it reads or writes it
    lost_cache: tuple[tuple[float, ...], np.ndarray, np.ndarray] | None = None
    # position (GLOBAL_POSITION_INT)
    pos_t_s: float | None = None
    east: float = 0.0
    north: float = 0.0
    alt_m: float = 0.0
    vel_e: float = 0.0
    vel_n: float = 0.0
    # attitude (ATTITUDE)
    att_t_s: float | None = None
    roll_rad: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate: float = 0.0
    # heartbeat
    custom_mode: int | None = None
    base_mode: int = 0
    # the vehicle's own wind estimate (WIND), filtered (gcs_planner.fleet.wind)
    wind: WindFilter = field(default_factory=WindFilter)

    def __post_init__(self) -> None:
        self.wind.name = f"uav{self.sysid}"

    @property
    def params_known(self) -> bool:
        """True once the bring-up read the airspeed, roll limit and camera cone."""
        return None not in (self.airspeed_mps, self.roll_limit_rad, self.tan_fov)

    @property
    def state_known(self) -> bool:
        """True once a position and an attitude were reported."""
        return self.pos_t_s is not None and self.att_t_s is not None

    def silent_for_sim_s(self, wall_s: float) -> float:
        """Sim seconds since anything was heard from this vehicle (see module doc)."""
        return max(0.0, wall_s - self.last_rx_wall) * self.clock.rate

    def position_at(self, t_s: float) -> tuple[float, float]:
        """Reported position extrapolated (straight, at the reported ground velocity) to t_s."""
        if self.pos_t_s is None:
            return self.east, self.north
        dt = min(MAX_EXTRAPOLATION_S, max(-MAX_EXTRAPOLATION_S, t_s - self.pos_t_s))
        return self.east + self.vel_e * dt, self.north + self.vel_n * dt
