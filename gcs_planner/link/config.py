"""Link tuning of the ground station: rates, timeouts, the parameter names a bring-up reads, the fallback.

Rates are in Hz of sim time, timeouts in wall seconds (they are about the network). One frozen
:class:`LinkConfig` is shared by every vehicle link of a run.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.arduplane import GUIDED_TIMEOUT_S
from protocol.mavlink_codec import mavlink

__all__ = ["LinkConfig"]


@dataclass(frozen=True)
class LinkConfig:
    """Link tuning (frozen). Rates in Hz of sim time, timeouts in wall seconds.

    Attributes:
        lockstep: pace the simulator (``gcs-planner --lockstep``, :mod:`gcs_planner.link.lockstep`).
        handshake_timeout_s: wall seconds to wait for the answer to the first release.
        setpoint_hz: roll setpoints per sim second (also lockstep's sub-steps per second).
        heartbeat_hz: GCS HEARTBEATs per sim second.
        max_wall_hz: cap of both streams in wall time (at a high speed-up).
        probe_interval_s: wall seconds between HEARTBEATs while connecting or lost.
        request_timeout_s: wall seconds to wait for each answer of a bring-up request.
        request_retries: attempts per bring-up command (SET_MESSAGE_INTERVAL, DO_SET_MODE).
        required_retries: attempts per required parameter; all unanswered after them (about
            ``required_retries * request_timeout_s``) is one error and no engagement.
        optional_retries: attempts per optional parameter before its default is used.
        camera_retries: attempts at CAMERA_INFORMATION from the camera component.
        param_airspeed, param_roll_limit: the required parameters (cruise airspeed m/s, roll
            limit deg; ArduPlane's names).
        param_roll_tau, param_roll_rate: the optional roll response (time constant s, max rate deg/s).
        param_guided_timeout, param_loiter_radius: ArduPlane's GUIDED fallback (s, m), to
            predict a vehicle whose link is lost.
        camera_compid: the camera's component id (MAV_COMP_ID_CAMERA, same system id).
        no_camera_tan_fov: tan of the half angle a vehicle without a camera component is planned
            with (the map's nominal camera; set by the app from the scenario's ``[sensor]``).
        rates_hz: autopilot message id -> rate (Hz, sim time) to request.
        camera_streams: message ids asked of the camera component at its own rate (interval 0).
        reposition_period_s: sim seconds between MAV_CMD_DO_REPOSITION fallbacks sent to an
            ACTIVE vehicle (0: none; never in lockstep), see :mod:`gcs_planner.link.fallback`.
        reposition_lead_s: how far ahead (sim s) the fallback point is predicted along the plan.
        handback_layer_m: at the end of a run, the k-th ACTIVE vehicle (by system id) is sent
            its last fallback point at its engaged height + k times this (0: no hand-back),
            so that the planes the ground station lets go do not loiter in one layer.
        fallback_margin_m: the fallback points of vehicles flying within this height of each
            other are kept ``2 x loiter radius + this`` apart (:func:`uavworld.loiters.apart`),
            so that if the ground station dies their loiter circles keep this distance.
    """

    lockstep: bool = False
    handshake_timeout_s: float = 10.0
    setpoint_hz: float = 10.0
    heartbeat_hz: float = 1.0
    max_wall_hz: float = 100.0
    probe_interval_s: float = 0.1
    request_timeout_s: float = 0.5
    request_retries: int = 10
    required_retries: int = 20
    optional_retries: int = 3
    camera_retries: int = 3
    param_airspeed: str = "AIRSPEED_CRUISE"
    param_roll_limit: str = "ROLL_LIMIT_DEG"
    param_roll_tau: str = "RLL2SRV_TCONST"
    param_roll_rate: str = "RLL2SRV_RMAX"
    param_guided_timeout: str = "GUID_TIMEOUT"
    param_loiter_radius: str = "WP_LOITER_RAD"
    camera_compid: int = mavlink.MAV_COMP_ID_CAMERA
    no_camera_tan_fov: float = 1.0
    #: GLOBAL_POSITION_INT, ATTITUDE (20 Hz: the roll response is identified from it), SYSTEM_TIME,
    #: WIND (the vehicle's own wind estimate: the ground station's only source of the wind; 2 Hz
    #: as the in-process experiments fuse it).
    rates_hz: tuple[tuple[int, float], ...] = (
        (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0), (mavlink.MAVLINK_MSG_ID_ATTITUDE, 20.0),
        (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0), (mavlink.MAVLINK_MSG_ID_WIND, 2.0))
    camera_streams: tuple[int, ...] = (mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS,)
    reposition_period_s: float = 2.0
    reposition_lead_s: float = GUIDED_TIMEOUT_S
    handback_layer_m: float = 50.0
    fallback_margin_m: float = 50.0
