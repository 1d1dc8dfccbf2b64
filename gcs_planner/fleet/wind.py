"""The ground station's per-vehicle wind estimate, from ArduPilot's ``WIND`` message (pure).

The ground station does not know the wind: each vehicle's autopilot estimates it and streams
``WIND`` (ardupilotmega id 168: ``direction`` = where the wind comes FROM, degrees, 0 = north,
clockwise; ``speed`` m/s; ``speed_z`` unused). :func:`wind_to_en` turns that into the planner's
(east, north) wind velocity, the vector the air mass moves along: wind FROM the north at 5 m/s
is (0, -5).

:class:`WindFilter` smooths the reports of one vehicle with a first-order (exponential) filter
in *sim time*, on the two components (never on the direction, which wraps):

    w <- w + (1 - exp(-dt / tau)) (w_reported - w),   dt = sim seconds since the last report,

``tau`` = :data:`WIND_TAU_S` (10 s of sim time) by default: the autopilot's estimate is noisy
from report to report but the wind the planner needs (for its 5 s horizon) changes slowly.
The first accepted report initialises the estimate; a sim clock that goes back by more than
1 s (a restarted simulator) starts over. Reports that are non-finite, negative, faster than
``max_speed_mps`` (:data:`MAX_WIND_MPS`, 40 m/s: more than a small fixed-wing's airspeed) or
with a direction outside [-360, 720] degrees are rejected, counted by reason and logged (the
first few of each reason, then every 100th), never fused.

Used for every :class:`~gcs_planner.contract.UavObs` the fleet builds (``wind_east_mps`` /
``wind_north_mps``), the prediction of a vehicle to the decision instant and the lost-vehicle
obstacle prediction. Departure from the seed paper (see ``docs/method.md`` §1): the paper
plans in still air; the cost's roll-out takes each vehicle's wind from its UavObs.
"""

from __future__ import annotations

import logging
import math
from collections import Counter

__all__ = ["MAX_WIND_MPS", "WIND_TAU_S", "WindFilter", "wind_to_en"]

log = logging.getLogger(__name__)

#: Time constant of the exponential smoothing, s of sim time.
WIND_TAU_S = 10.0
#: A reported wind faster than this (m/s) is rejected as absurd.
MAX_WIND_MPS = 40.0
#: Log the first this-many rejections of each reason, then every 100th.
_LOG_FIRST = 3


def wind_to_en(direction_deg: float, speed_mps: float) -> tuple[float, float]:
    """(east, north) wind velocity, m/s, of a wind blowing FROM ``direction_deg`` (0 = north, cw)."""
    d = math.radians(direction_deg)
    return -speed_mps * math.sin(d), -speed_mps * math.cos(d)


class WindFilter:
    """Filtered wind estimate of one vehicle (see the module doc).

    Args:
        tau_s: time constant, s of sim time (> 0).
        max_speed_mps: reports faster than this are rejected.
        name: for the log (e.g. ``uav2``).
    """

    def __init__(self, tau_s: float = WIND_TAU_S, max_speed_mps: float = MAX_WIND_MPS,
                 name: str = "uav") -> None:
        if not (tau_s > 0 and math.isfinite(tau_s)):
            raise ValueError(f"wind filter time constant must be > 0, got {tau_s!r}")
        self.tau_s = float(tau_s)
        self.max_speed_mps = float(max_speed_mps)
        self.name = name
        self.east_mps = 0.0
        self.north_mps = 0.0
        self.t_s: float | None = None  # sim time of the last accepted report
        self.accepted = 0
        self.rejected: Counter[str] = Counter()

    @property
    def known(self) -> bool:
        """True once a report was accepted (before that the estimate is still air)."""
        return self.t_s is not None

    @property
    def en(self) -> tuple[float, float]:
        """The estimate (east, north), m/s; (0, 0) until a report arrives."""
        return self.east_mps, self.north_mps

    @property
    def speed_mps(self) -> float:
        """The filtered wind speed, m/s."""
        return math.hypot(self.east_mps, self.north_mps)

    @property
    def from_deg(self) -> float:
        """Direction the estimated wind comes FROM, degrees in [0, 360)."""
        return math.degrees(math.atan2(-self.east_mps, -self.north_mps)) % 360.0

    def _reject(self, reason: str, detail: str) -> bool:
        self.rejected[reason] += 1
        n = self.rejected[reason]
        if n <= _LOG_FIRST or n % 100 == 0:
            log.warning("%s: WIND rejected (%s: %s), %d so far", self.name, reason, detail, n)
        return False

    def update(self, t_s: float, direction_deg: float, speed_mps: float) -> bool:
        """Fuse one WIND report stamped with sim time ``t_s``; False if it was rejected."""
        try:
            t, d, s = float(t_s), float(direction_deg), float(speed_mps)
        except (TypeError, ValueError):
            return self._reject("unreadable", f"{direction_deg!r} deg, {speed_mps!r} m/s")
        if not all(math.isfinite(v) for v in (t, d, s)):
            return self._reject("non-finite", f"{d} deg, {s} m/s at t={t}")
        if s < 0 or s > self.max_speed_mps:
            return self._reject("speed out of range", f"{s:.1f} m/s (0..{self.max_speed_mps:.0f})")
        if not -360.0 <= d <= 720.0:
            return self._reject("direction out of range", f"{d:.1f} deg")
        e, n = wind_to_en(d, s)
        if self.t_s is None or t < self.t_s - 1.0:  # first report, or a restarted sim clock
            self.east_mps, self.north_mps = e, n
        else:
            a = 1.0 - math.exp(-max(0.0, t - self.t_s) / self.tau_s)
            self.east_mps += a * (e - self.east_mps)
            self.north_mps += a * (n - self.north_mps)
        self.t_s = t if self.t_s is None or t < self.t_s - 1.0 else max(self.t_s, t)
        self.accepted += 1
        return True

    def as_dict(self) -> dict[str, object]:
        """For the run summary."""
        return {"east_mps": round(self.east_mps, 3) + 0.0, "north_mps": round(self.north_mps, 3) + 0.0,
                "speed_mps": round(self.speed_mps, 3), "from_deg": round(self.from_deg, 1) if self.known else None,
                "reports": self.accepted, "rejected": dict(self.rejected), "tau_s": self.tau_s}
