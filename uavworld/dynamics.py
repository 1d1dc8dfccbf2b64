"""Fixed-wing Dubins kinematics and the roll autopilot (pure numpy, broadcasting).

Frame and sign conventions: positions are local ENU metres (east, north); the heading
``yaw`` is the aviation heading in radians from north, clockwise (MAVLink's NED yaw), and
a positive roll banks right, so it turns clockwise (yaw increases). This is the paper's
model (Sec. 2.1) written in the NED horizontal frame, where the paper's x is north and y
is east: north' = v cos(yaw), east' = v sin(yaw), yaw' = g tan(roll) / v.

Every function broadcasts over arbitrary array shapes, so one call steps a whole fleet
or a whole optimizer population of roll sequences.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from uavworld.angles import wrap_pi
from uavworld.arrays import F64

__all__ = [
    "GRAVITY_MPS2",
    "STRAIGHT_ROLL_RAD",
    "dubins_step",
    "roll_autopilot_step",
    "turn_radius_m",
    "turn_rate_rps",
]

GRAVITY_MPS2 = 9.80665
#: Below this roll magnitude the straight-flight branch (paper eq. 3, corrected) is used.
STRAIGHT_ROLL_RAD = 1e-6


def turn_rate_rps(roll_rad: ArrayLike, airspeed_mps: ArrayLike) -> F64:
    """Coordinated-turn rate g*tan(roll)/v in rad/s (paper eq. 1, third line)."""
    return GRAVITY_MPS2 * np.tan(np.asarray(roll_rad, dtype=np.float64)) / np.asarray(airspeed_mps, dtype=np.float64)


def turn_radius_m(roll_rad: ArrayLike, airspeed_mps: ArrayLike) -> F64:
    """Turn radius v^2/(g*tan(roll)) in metres (infinite at zero roll)."""
    with np.errstate(divide="ignore"):
        return np.asarray(airspeed_mps, dtype=np.float64) ** 2 / (GRAVITY_MPS2 * np.abs(np.tan(np.asarray(roll_rad, dtype=np.float64))))


def dubins_step(
    east: ArrayLike,
    north: ArrayLike,
    yaw: ArrayLike,
    roll: ArrayLike,
    airspeed_mps: ArrayLike,
    dt_s: float,
    wind_east_mps: float = 0.0,
    wind_north_mps: float = 0.0,
) -> tuple[F64, F64, F64]:
    """Advance the Dubins vehicle by ``dt_s`` with the roll held constant (zero-order hold).

    Implements the paper's eqs. 2-3 with the errata of ``docs/method.md`` §2: one speed
    v (eqs. 1-2 mix v_a and v_g), the straight branch uses cos/sin of the heading (eq. 3
    prints cos/sin of the turn rate), and the straight branch is taken when
    ``|roll| < STRAIGHT_ROLL_RAD`` instead of dividing by a vanishing turn rate. The arc
    is integrated exactly; a steady wind adds ``wind * dt`` to the ground track (the air
    mass drifts; heading dynamics are unchanged).

    Returns:
        (east, north, yaw) after the step, yaw wrapped to [-pi, pi).
    """
    e = np.asarray(east, dtype=np.float64)
    n = np.asarray(north, dtype=np.float64)
    psi = np.asarray(yaw, dtype=np.float64)
    phi = np.asarray(roll, dtype=np.float64)
    v = np.asarray(airspeed_mps, dtype=np.float64)
    rate = GRAVITY_MPS2 * np.tan(phi) / v
    turning = np.abs(phi) >= STRAIGHT_ROLL_RAD
    safe_rate = np.where(turning, rate, 1.0)
    psi_new = psi + rate * dt_s
    sin0, cos0 = np.sin(psi), np.cos(psi)
    sin1, cos1 = np.sin(psi_new), np.cos(psi_new)
    # Turning: exact arc. north' = v cos(psi) -> north += v/rate (sin1 - sin0);
    #          east' = v sin(psi) -> east += v/rate (cos0 - cos1).
    d_north = np.where(turning, v / safe_rate * (sin1 - sin0), v * dt_s * cos0)
    d_east = np.where(turning, v / safe_rate * (cos0 - cos1), v * dt_s * sin0)
    e_new = e + d_east + wind_east_mps * dt_s
    n_new = n + d_north + wind_north_mps * dt_s
    psi_wrapped = wrap_pi(psi_new)
    return e_new, n_new, psi_wrapped


def roll_autopilot_step(
    roll: ArrayLike,
    roll_cmd: ArrayLike,
    dt_s: float,
    time_constant_s: ArrayLike,
    rate_limit_rps: ArrayLike,
    roll_limit_rad: ArrayLike,
) -> F64:
    """First-order roll response with a rate limit, clamped to the roll limit.

    The command is clamped to ``[-roll_limit, roll_limit]``; the roll then moves toward it
    as the exact solution of ``roll' = (cmd - roll)/tau`` over ``dt_s``, with the change in
    one step limited to ``rate_limit * dt_s``.
    """
    phi = np.asarray(roll, dtype=np.float64)
    lim = np.asarray(roll_limit_rad, dtype=np.float64)
    cmd = np.clip(np.asarray(roll_cmd, dtype=np.float64), -lim, lim)
    target = cmd + (phi - cmd) * np.exp(-dt_s / np.asarray(time_constant_s, dtype=np.float64))
    max_step = np.asarray(rate_limit_rps, dtype=np.float64) * dt_s
    step = np.clip(target - phi, -max_step, max_step)
    return np.clip(phi + step, -lim, lim)
