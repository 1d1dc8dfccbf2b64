"""Fleet navigation laws: roll commands for loiter, go-to-point, fixed roll, wings level (pure).

Each UAV has one navigation target (a row of :class:`FleetNav`), set by its flight mode in
``sim_vehicle.vehicle.plane``; :func:`roll_commands` turns every row into a roll command in one
vectorised call at the nav rate.

- ``LEVEL``: wings level (MANUAL/FBWA/STABILIZE without RC input).
- ``FIXED_ROLL``: hold ``roll`` (GUIDED attitude setpoints; CIRCLE uses roll_limit/3 as
  ArduPlane's mode_circle does).
- ``LOITER``: circle centre (``cx``, ``cy``) with radius ``|radius|``; radius > 0 turns
  clockwise seen from above (right bank), < 0 counter-clockwise, as ArduPlane's
  WP_LOITER_RAD. Uses the Lyapunov guidance vector field (Frew, Lawrence & Morris 2008)
  with its heading-rate feed-forward; LOITER, RTL, GUIDED-without-setpoints and AUTO's final
  loiter all use it.
- ``GOTO``: fly straight at the point (``cx``, ``cy``) (AUTO mission legs).

Heading loop: roll = atan(v * (omega_ff + K_HEADING * heading_error) / g), clamped to the
roll limit, so at zero error the vehicle flies exactly the field's turn rate.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from uavworld.angles import wrap_pi
from uavworld.arrays import F64
from uavworld.dynamics import GRAVITY_MPS2

__all__ = ["K_HEADING", "FleetNav", "NavKind", "goto_roll", "loiter_roll", "roll_commands"]

#: Heading-error gain of the roll law, 1/s (heading error decays at this rate when unsaturated).
K_HEADING = 0.5


class NavKind(IntEnum):
    """What a UAV's navigation target is (module docstring): the row's ``FleetNav.kind``."""

    LEVEL = 0
    FIXED_ROLL = 1
    LOITER = 2
    GOTO = 3


def loiter_roll(east: F64, north: F64, yaw: F64, airspeed: F64, cx: F64, cy: F64,
                radius: F64, roll_limit: F64) -> F64:
    """Roll commands (rad) that converge onto the loiter circle (vectorised, shapes (N,)).

    Lyapunov guidance vector field for a circle of radius r around c, position p - c = (x, y)
    (east, north), d = |p - c|, lambda = +1 clockwise / -1 counter-clockwise::

        x' = -v / (d (d^2 + r^2)) * (x (d^2 - r^2) - lambda 2 r d y)
        y' = -v / (d (d^2 + r^2)) * (y (d^2 - r^2) + lambda 2 r d x)
        omega_ff = lambda 4 v r d^2 / (d^2 + r^2)^2     (the field's own turn rate)

    The desired heading is atan2(x', y') (from north, clockwise).
    """
    r = np.maximum(np.abs(radius), 1.0)
    lam = np.where(radius < 0, -1.0, 1.0)
    x = east - cx
    y = north - cy
    d2 = x * x + y * y
    d = np.sqrt(d2)
    dd = np.maximum(d, 1e-6)
    k = -airspeed / (dd * (d2 + r * r))
    vx = k * (x * (d2 - r * r) - lam * 2.0 * r * dd * y)
    vy = k * (y * (d2 - r * r) + lam * 2.0 * r * dd * x)
    psi_d = np.where(d > 1e-3, np.arctan2(vx, vy), yaw)  # at the centre: keep flying straight
    omega_ff = lam * 4.0 * airspeed * r * d2 / (d2 + r * r) ** 2
    err = wrap_pi(psi_d - yaw)
    roll = np.arctan(airspeed * (omega_ff + K_HEADING * err) / GRAVITY_MPS2)
    out: F64 = np.clip(roll, -roll_limit, roll_limit)
    return out


def goto_roll(east: F64, north: F64, yaw: F64, airspeed: F64, tx: F64, ty: F64, roll_limit: F64) -> F64:
    """Roll commands (rad) that turn each UAV toward the point (tx, ty) (vectorised)."""
    psi_d = np.arctan2(tx - east, ty - north)
    err = wrap_pi(psi_d - yaw)
    roll = np.arctan(airspeed * K_HEADING * err / GRAVITY_MPS2)
    return np.clip(roll, -roll_limit, roll_limit)


class FleetNav:
    """One navigation target per UAV, as arrays of shape (N,)."""

    def __init__(self, n: int) -> None:
        self.kind = np.zeros(n, dtype=np.int8)
        self.cx = np.zeros(n)
        self.cy = np.zeros(n)
        self.radius = np.full(n, 150.0)
        self.roll = np.zeros(n)

    def level(self, i: int) -> None:
        """UAV ``i`` flies wings level."""
        self.kind[i] = NavKind.LEVEL

    def fixed_roll(self, i: int, roll_rad: float) -> None:
        """UAV ``i`` holds roll ``roll_rad`` (rad, right wing down positive; clamped to its limit)."""
        self.kind[i] = NavKind.FIXED_ROLL
        self.roll[i] = roll_rad

    def loiter(self, i: int, cx: float, cy: float, radius_m: float) -> None:
        """UAV ``i`` circles (``cx``, ``cy``) (local ENU, m); ``radius_m`` > 0 clockwise, < 0 counter-clockwise."""
        self.kind[i] = NavKind.LOITER
        self.cx[i], self.cy[i], self.radius[i] = cx, cy, radius_m

    def goto(self, i: int, tx: float, ty: float) -> None:
        """UAV ``i`` flies straight at the point (``tx``, ``ty``) (local ENU, m)."""
        self.kind[i] = NavKind.GOTO
        self.cx[i], self.cy[i] = tx, ty


def roll_commands(nav: FleetNav, east: F64, north: F64, yaw: F64, airspeed: F64, roll_limit: F64) -> F64:
    """Roll command (rad) for every UAV from its navigation target, clamped to its roll limit."""
    out = np.zeros_like(east)
    kind = nav.kind
    sel = kind == NavKind.LOITER
    if sel.any():
        out[sel] = loiter_roll(east[sel], north[sel], yaw[sel], airspeed[sel], nav.cx[sel],
                               nav.cy[sel], nav.radius[sel], roll_limit[sel])
    sel = kind == NavKind.GOTO
    if sel.any():
        out[sel] = goto_roll(east[sel], north[sel], yaw[sel], airspeed[sel], nav.cx[sel],
                             nav.cy[sel], roll_limit[sel])
    sel = kind == NavKind.FIXED_ROLL
    if sel.any():
        out[sel] = np.clip(nav.roll[sel], -roll_limit[sel], roll_limit[sel])
    return out
