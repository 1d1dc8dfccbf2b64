"""The simulated gimbals: each vehicle's camera pointing, its command, one physics step (pure).

The pointable sensor of :mod:`uavworld.camera` on every vehicle of the world, held as (N,)
arrays like the rest of :class:`sim_vehicle.world.World`'s fleet state:

- **State**: each gimbal's actual earth-frame pointing, ``yaw`` (rad, clockwise from north)
  and ``pitch`` (rad, -pi/2 straight down): :attr:`GimbalBank.yaw`, :attr:`GimbalBank.pitch`.
  Every gimbal starts straight down with yaw 0.
- **Command** (one per gimbal, the last one given wins):

  * ``NEUTRAL`` (the start, ``MAV_CMD_DO_SET_ROI_NONE``): straight down, the yaw kept;
  * ``ANGLES``: a pitch and a yaw, the yaw earth-frame (from north) or vehicle-frame (from the
    vehicle's heading, so the camera turns with the aircraft: MAVLink's "yaw follow"); an
    axis without an angle turns at its commanded rate instead (elevation and heading rates,
    0: it holds where it is), as MAVLink's rate commands ask;
  * ``ROI``: a region of interest, a point ``(x, y, z)`` of the local ENU frame (z above the
    ground): the boresight toward it from the vehicle's position *now*, every step, so a
    moving aircraft keeps the point in view.

  The commanded pointing is brought within the tilt limit by :func:`uavworld.camera.clamp_tilt`
  (an ROI beyond the limit is looked at as nearly as the gimbal can).
- **Step** (:meth:`GimbalBank.step`, once per physics tick): each boresight turns toward its
  command along the great circle at most ``slew_rate x dt`` (:func:`uavworld.camera.slew`).

A nadir world has no gimbal bank: its cameras look straight down, ``(0, -pi/2)``, always.
The MAVLink side (validation, limits, the gimbal protocol v2 messages) is
:mod:`sim_vehicle.payload.gimbal_manager`.
"""

from __future__ import annotations

import math

import numpy as np

from uavworld.arrays import F64
from uavworld.camera import NADIR_PITCH, clamp_tilt, slew

__all__ = ["ANGLES", "NEUTRAL", "ROI", "GimbalBank"]

#: Command kinds (:attr:`GimbalBank.mode`).
NEUTRAL, ANGLES, ROI = 0, 1, 2


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class GimbalBank:
    """N earth-stabilised pointable gimbals: state, commands and the physics step.

    Command through :meth:`set_neutral`, :meth:`set_pointing` / :meth:`set_angles` and
    :meth:`set_roi` (the step reads a plain-float copy of the commands they refresh); the
    state arrays (:attr:`yaw`, :attr:`pitch`) are the gimbals' and may be read or set.

    Args:
        n: number of gimbals (one per vehicle).
        max_tilt: largest tilt of the boresight from straight down, rad.
        slew_rate: largest angular rate of the boresight, rad/s.
    """

    def __init__(self, n: int, max_tilt: float, slew_rate: float) -> None:
        if not (math.isfinite(max_tilt) and 0.0 <= max_tilt < 0.5 * math.pi):
            raise ValueError(f"max_tilt must be in [0, pi/2), got {max_tilt!r}")
        if not (math.isfinite(slew_rate) and slew_rate > 0.0):
            raise ValueError(f"slew_rate must be > 0, got {slew_rate!r}")
        self.n = n
        self.max_tilt = float(max_tilt)
        self.slew_rate = float(slew_rate)
        #: Actual earth-frame pointing, rad.
        self.yaw = np.zeros(n)
        self.pitch = np.full(n, NADIR_PITCH)
        #: Command kind per gimbal (:data:`NEUTRAL`, :data:`ANGLES`, :data:`ROI`).
        self.mode = np.full(n, NEUTRAL, dtype=np.int64)
        #: ANGLES: commanded yaw (earth frame, or from the heading where ``yaw_vehicle_frame``), pitch.
        self.cmd_yaw = np.zeros(n)
        self.cmd_pitch = np.full(n, NADIR_PITCH)
        self.yaw_vehicle_frame = np.zeros(n, dtype=bool)
        #: ANGLES: rates of the axes whose angle is NaN, rad/s (elevation, heading).
        self.pitch_rate = np.zeros(n)
        self.yaw_rate = np.zeros(n)
        #: ROI: the point looked at, local ENU (z above the ground).
        self.roi = np.zeros((n, 3))
        #: Rates of the last step, rad/s: elevation and heading (0 while still).
        self.pitch_speed = np.zeros(n)
        self.yaw_speed = np.zeros(n)
        self._dirty = True  # the commands changed since the step last read them

    # ---------------------------------------------------------------- commands

    def _check(self, index: int) -> int:
        i = int(index)
        if not 0 <= i < self.n:
            raise IndexError(f"gimbal index {index!r} out of range 0..{self.n - 1}")
        return i

    def set_neutral(self, index: int) -> None:
        """Gimbal ``index`` looks straight down (keeping its yaw)."""
        self.mode[self._check(index)] = NEUTRAL
        self._dirty = True

    def set_angles(self, index: int, yaw: float, pitch: float, *, vehicle_frame: bool = False) -> None:
        """Gimbal ``index`` points at (``yaw``, ``pitch``) rad; pitch clamped to the tilt limit.

        ``vehicle_frame``: the yaw is from the vehicle's heading (it turns with the aircraft),
        else from north. Non-finite angles raise :class:`ValueError`, the command unchanged.
        """
        if not (math.isfinite(yaw) and math.isfinite(pitch)):
            raise ValueError(f"gimbal angles must be finite, got yaw={yaw!r} pitch={pitch!r}")
        self.set_pointing(index, pitch, yaw, vehicle_frame=vehicle_frame)

    def set_pointing(self, index: int, pitch: float | None, yaw: float | None, pitch_rate: float | None = None,
                     yaw_rate: float | None = None, *, vehicle_frame: bool = False) -> None:
        """Gimbal ``index``: each axis to its angle (rad) or, without one, at its rate (rad/s, None: 0).

        The MAVLink form of :meth:`set_angles` (``DO_GIMBAL_MANAGER_PITCHYAW``, rates from
        MAVProxy's ``gimbal rate``). A given pitch is clamped to the tilt limit; an angle or
        rate that is given must be finite (:class:`ValueError`, the command unchanged).
        """
        i = self._check(index)
        for what, v in (("pitch", pitch), ("yaw", yaw), ("pitch rate", pitch_rate), ("yaw rate", yaw_rate)):
            if v is not None and not math.isfinite(v):
                raise ValueError(f"gimbal {what} must be finite, got {v!r}")
        self.mode[i] = ANGLES
        self._dirty = True
        self.cmd_yaw[i] = math.nan if yaw is None else math.remainder(float(yaw), 2.0 * math.pi)
        self.cmd_pitch[i] = math.nan if pitch is None else float(clamp_tilt(0.0, pitch, self.max_tilt)[1])
        self.pitch_rate[i] = 0.0 if pitch is None and pitch_rate is None else float(pitch_rate or 0.0)
        self.yaw_rate[i] = 0.0 if yaw is None and yaw_rate is None else float(yaw_rate or 0.0)
        self.yaw_vehicle_frame[i] = bool(vehicle_frame)

    def set_roi(self, index: int, xyz: tuple[float, float, float] | None) -> None:
        """Gimbal ``index`` looks at the point ``xyz`` (local ENU, z above ground); None: neutral.

        A non-finite point raises :class:`ValueError`, the command unchanged.
        """
        i = self._check(index)
        if xyz is None:
            self.set_neutral(i)
            return
        p = np.asarray(xyz, dtype=np.float64)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"a region of interest is 3 finite numbers, got {xyz!r}")
        self.mode[i] = ROI
        self._dirty = True
        self.roi[i] = p

    # ---------------------------------------------------------------- stepping

    def _commanded_one(self, i: int, pos: list[float], heading: float, dt: float,
                       yaw: float, pitch: float) -> tuple[float, float]:
        mode = self._modes[i]
        if mode == NEUTRAL:
            return yaw, NADIR_PITCH
        if mode == ANGLES:
            cy, cp = self._cmd[i]
            ty = yaw + self._rates[i][1] * dt if math.isnan(cy) else cy + (heading if self._follow[i] else 0.0)
            tp = pitch + self._rates[i][0] * dt if math.isnan(cp) else cp
        else:
            rx, ry, rz = self._roi[i]
            dx, dy, dz = rx - pos[0], ry - pos[1], rz - pos[2]
            horiz = math.hypot(dx, dy)
            ty = math.atan2(dx, dy) if horiz > 0.0 else 0.0
            tp = math.atan2(dz, horiz) if (horiz > 0.0 or dz > 0.0) else NADIR_PITCH
        tp = min(NADIR_PITCH + self.max_tilt, max(NADIR_PITCH, tp))
        if not (math.isfinite(ty) and math.isfinite(tp)):
            return yaw, pitch
        return _wrap(ty), tp

    def _snapshot(self) -> None:
        """The commands as plain Python values, refreshed after each command (the step reads these)."""
        self._modes = self.mode.tolist()
        self._cmd = list(zip(self.cmd_yaw.tolist(), self.cmd_pitch.tolist(), strict=True))
        self._rates = list(zip(self.pitch_rate.tolist(), self.yaw_rate.tolist(), strict=True))
        self._follow = self.yaw_vehicle_frame.tolist()
        self._roi = self.roi.tolist()

    def commanded(self, positions: F64, headings: F64, dt: float = 0.0) -> tuple[F64, F64]:
        """(N,) commanded earth-frame (yaw, pitch), within the tilt limit, for the vehicles now.

        ``positions`` (N, 3) local ENU, ``headings`` (N,) rad from north; an axis turning at
        a rate is commanded ``rate x dt`` on from where it is. Where the command cannot be
        evaluated (an unknown position or heading, NaN) it is the current pointing.
        """
        self._snapshot()
        pos, hdg = np.asarray(positions, dtype=np.float64).tolist(), np.asarray(headings, dtype=np.float64).tolist()
        out = [self._commanded_one(i, pos[i], hdg[i], dt, y, p)
               for i, (y, p) in enumerate(zip(self.yaw.tolist(), self.pitch.tolist(), strict=True))]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    def step(self, dt: float, positions: F64, headings: F64) -> None:
        """One physics step of ``dt`` s: every boresight turns toward its command within the slew rate."""
        if self._dirty:
            self._snapshot()
            self._dirty = False
        pos, hdg = positions.tolist(), headings.tolist()
        yaws, pitches = self.yaw.tolist(), self.pitch.tolist()
        max_step = self.slew_rate * dt
        ny, np_, ys, ps = [], [], [], []
        for i in range(self.n):
            y0, p0 = yaws[i], pitches[i]
            ty, tp = self._commanded_one(i, pos[i], hdg[i], dt, y0, p0)
            y1, p1 = slew(y0, p0, ty, tp, max_step)
            ny.append(y1)
            np_.append(p1)
            ys.append(_wrap(y1 - y0) / dt)
            ps.append((p1 - p0) / dt)
        self.yaw, self.pitch = np.array(ny), np.array(np_)
        self.yaw_speed, self.pitch_speed = np.array(ys), np.array(ps)

    def pointing(self) -> F64:
        """(N, 2) actual earth-frame (yaw, pitch), rad (a copy)."""
        return np.column_stack([self.yaw, self.pitch])
