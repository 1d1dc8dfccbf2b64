"""The pointable camera: a cone about the gimbal's boresight, its limits, and how it slews (pure).

[ours] The paper's sensor (eqs. 4-5, :mod:`uavworld.visibility`) is a cone held straight down:
the target is seen within ``h tan(theta)`` of the aircraft's ground point, line of sight
permitting. A tracking aircraft's gimbal points instead (ArduPilot's mount with a region of
interest, MAVLink's gimbal protocol v2). This module is that sensor, shared by the simulator
(what a camera sees, where its gimbal looks, how fast it turns) and the planner (where a
camera *could* see from a predicted position):

- **Pointing** is earth-frame, in MAVLink's gimbal convention: ``yaw`` the boresight's heading
  (rad, clockwise from north), ``pitch`` its elevation (rad, 0 level, -pi/2 straight down). The
  boresight is the unit ENU vector :func:`boresight`. The gimbal is earth-stabilised (it takes
  out the aircraft's roll and pitch), so its limits are about the local vertical: the tilt
  from straight down, ``pi/2 + pitch``, is at most ``max_tilt`` (:func:`clamp_tilt`).
- **Seen** (:func:`in_cone`, :func:`visible_pointed`): the line of sight from the camera to the
  target point (``TARGET_HEIGHT_M`` above the ground) is within ``half_angle`` of the
  boresight, no longer than ``max_range`` (the slant range at which the target is still
  recognised), and clear of buildings (:func:`uavworld.visibility.line_of_sight_clear`, the
  occlusion test of the nadir camera).
- **Slew** (:func:`slew`): the boresight turns toward the commanded direction along the great
  circle between them at most ``rate x dt`` per step. A two-axis gimbal's yaw axis would have
  to whip round near straight down; the great-circle rate is the angular speed of the image,
  which is what a gimbal's slew limit bounds in practice (documented simplification).
- **Reach** (:func:`pointable_reach_m`): with the boresight on the target (the region of
  interest the ground station commands), a target at horizontal distance ``d`` and height
  difference ``dz`` is seen iff ``atan(d / dz) <= max_tilt + half_angle`` and
  ``d^2 + dz^2 <= max_range^2`` (line of sight permitting): a disc of radius
  ``min(dz tan(max_tilt + half_angle), sqrt(max_range^2 - dz^2))``. It is the planner's
  pointable footprint, as ``h tan(theta)`` is the nadir one.

Defaults (``[sensor]`` in :mod:`uavworld.map`): half angle 20 deg, largest tilt 60 deg, slew
90 deg/s, range 600 m: a small stabilised EO gimbal of the kind fixed-wing tracking aircraft
carry (a 40 deg horizontal field of view at the wide end of a zoom lens; pitch travel of
+/- 90 deg or more on the hardware, here kept within 60 deg of the vertical because beyond it a
target at 200 m of altitude lies at over 400 m of slant range through the street canyons;
slew rates of small gimbals are 60-180 deg/s; 600 m is a generous recognition range for a car
in a 1080p image at 40 deg, about 1.4 pixel per 10 cm at 300 m).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavworld.visibility import TARGET_HEIGHT_M, line_of_sight_clear

__all__ = [
    "NADIR_PITCH",
    "boresight",
    "clamp_tilt",
    "in_cone",
    "pointable_reach_m",
    "pointing_to",
    "slew",
    "visible_pointed",
]

#: Pitch of a camera looking straight down, rad.
NADIR_PITCH = -0.5 * math.pi


def boresight(yaw: ArrayLike, pitch: ArrayLike) -> NDArray[np.float64]:
    """(..., 3) unit ENU vectors of earth-frame pointings (yaw from north clockwise, pitch up)."""
    y = np.asarray(yaw, dtype=np.float64)
    p = np.asarray(pitch, dtype=np.float64)
    c = np.cos(p)
    return np.stack(np.broadcast_arrays(c * np.sin(y), c * np.cos(y), np.sin(p)), axis=-1)


def pointing_to(camera_xyz: ArrayLike, point_xyz: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(yaw, pitch), rad, of the direction camera -> point (pitch -pi/2 when straight below).

    A point exactly below (or at) the camera gets yaw 0 and pitch -pi/2.
    """
    d = np.asarray(point_xyz, dtype=np.float64) - np.asarray(camera_xyz, dtype=np.float64)
    horiz = np.hypot(d[..., 0], d[..., 1])
    yaw = np.where(horiz > 0.0, np.arctan2(d[..., 0], d[..., 1]), 0.0)
    pitch = np.where((horiz > 0.0) | (d[..., 2] > 0.0), np.arctan2(d[..., 2], horiz), NADIR_PITCH)
    return yaw, pitch


def clamp_tilt(yaw: ArrayLike, pitch: ArrayLike, max_tilt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The nearest pointing within ``max_tilt`` (rad) of straight down: yaw kept, pitch clamped.

    Pitch above level is brought into range the same way (a gimbal does not look up).
    """
    y, p = np.broadcast_arrays(np.asarray(yaw, dtype=np.float64), np.asarray(pitch, dtype=np.float64))
    return y.copy(), np.clip(p, NADIR_PITCH, NADIR_PITCH + max_tilt)


def slew(yaw: float, pitch: float, yaw_cmd: float, pitch_cmd: float, max_step: float) -> tuple[float, float]:
    """The pointing after turning from (yaw, pitch) toward the command by at most ``max_step`` rad.

    The boresight moves along the great circle to the commanded one (spherical linear
    interpolation); within ``max_step`` it lands on the command exactly; toward the opposite
    direction it turns through the vertical plane of the current yaw. Plain floats: the
    simulator steps every gimbal with it at the physics rate, where numpy's per-call overhead
    on 3-vectors cost ~3x the whole step.
    """
    c0, c1 = math.cos(pitch), math.cos(pitch_cmd)
    a = (c0 * math.sin(yaw), c0 * math.cos(yaw), math.sin(pitch))
    b = (c1 * math.sin(yaw_cmd), c1 * math.cos(yaw_cmd), math.sin(pitch_cmd))
    ang = math.acos(min(1.0, max(-1.0, a[0] * b[0] + a[1] * b[1] + a[2] * b[2])))
    if ang <= max_step:
        return float(yaw_cmd), float(pitch_cmd)
    s = math.sin(ang)
    if s < 1e-12:  # opposite directions: turn through the vertical plane of the current yaw
        cb = math.cos(pitch + math.pi)
        b = (cb * math.sin(yaw), cb * math.cos(yaw), math.sin(pitch + math.pi))
        s, ang = 1.0, math.pi
    f = max_step / ang
    k0, k1 = math.sin((1.0 - f) * ang) / s, math.sin(f * ang) / s
    v = (k0 * a[0] + k1 * b[0], k0 * a[1] + k1 * b[1], k0 * a[2] + k1 * b[2])
    horiz = math.hypot(v[0], v[1])
    new_yaw = math.atan2(v[0], v[1]) if horiz > 1e-12 else float(yaw)
    return new_yaw, math.atan2(v[2], horiz)


def in_cone(
    camera_xyz: ArrayLike,
    yaw: ArrayLike,
    pitch: ArrayLike,
    target_xyz: ArrayLike,
    half_angle: float,
    max_range: float,
) -> NDArray[np.bool_]:
    """True where the target is within ``half_angle`` (rad) of the boresight and ``max_range`` (m)."""
    d = np.asarray(target_xyz, dtype=np.float64) - np.asarray(camera_xyz, dtype=np.float64)
    r2 = np.sum(d * d, axis=-1)
    dot = np.sum(d * boresight(yaw, pitch), axis=-1)
    cos_h = math.cos(half_angle)
    out: NDArray[np.bool_] = (r2 <= max_range * max_range) & (dot > 0.0) & (dot * dot >= cos_h * cos_h * r2)
    return out


def visible_pointed(
    camera_xyz: ArrayLike,
    yaw: ArrayLike,
    pitch: ArrayLike,
    target_xy: ArrayLike,
    buildings: NDArray[np.float64],
    half_angle: float,
    max_range: float,
    target_height_m: float = TARGET_HEIGHT_M,
) -> NDArray[np.bool_]:
    """The pointable camera's R_vis: in the cone about the actual boresight, in range, line of sight clear.

    Args:
        camera_xyz: (..., 3) camera positions (z = height above ground).
        yaw: (...) earth-frame boresight headings, rad.
        pitch: (...) boresight elevations, rad (-pi/2 straight down).
        target_xy: (..., 2) target ground positions (broadcast against the cameras).
        buildings: (B, 5) boxes.
        half_angle: the cone's half angle, rad.
        max_range: the largest slant range of a recognised target, m.
        target_height_m: height of the target's sight point, m.
    """
    g = np.asarray(target_xy, dtype=np.float64)
    tgt = np.concatenate([g, np.full(g.shape[:-1] + (1,), target_height_m)], axis=-1)
    cam, tgt = np.broadcast_arrays(np.asarray(camera_xyz, dtype=np.float64), tgt)
    cone = in_cone(cam, yaw, pitch, tgt, half_angle, max_range)
    out = np.zeros(cone.shape, dtype=bool)
    if cone.any():
        out[cone] = line_of_sight_clear(cam[cone], tgt[cone], buildings)
    return out


def pointable_reach_m(height_m: ArrayLike, half_angle: float, max_tilt: float, max_range: float) -> NDArray[np.float64]:
    """Horizontal radius within which a gimbal pointed at the target sees it (occlusion aside), m.

    ``height_m`` is the camera's height above the target's sight point. The cone's edge at
    the largest tilt reaches off-nadir angle ``max_tilt + half_angle`` (unbounded from 90
    deg on), the range ``sqrt(max_range^2 - h^2)`` (0 when the camera is higher than the range).
    """
    h = np.asarray(height_m, dtype=np.float64)
    edge = max_tilt + half_angle
    by_tilt = np.full(h.shape, np.inf) if edge >= 0.5 * math.pi else h * math.tan(edge)
    by_range = np.sqrt(np.maximum(max_range * max_range - h * h, 0.0))
    return np.asarray(np.minimum(by_tilt, by_range), dtype=np.float64)
