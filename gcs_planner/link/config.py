"""Link tuning of the ground station: rates, timeouts and the parameter names a bring-up reads.

Rates are in Hz of sim time, timeouts in wall seconds (they are about the network). One frozen
:class:`LinkConfig` is shared by every vehicle link of a run.
"""

from __future__ import annotations

from dataclasses import dataclass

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
        request_retries: attempts per bring-up request.
        param_airspeed, param_roll_limit, param_fov_half: the parameters every bring-up reads
            (cruise airspeed m/s, roll limit deg, camera cone half angle deg).
        param_roll_tau, param_roll_rate: the optional roll response (time constant s, max rate deg/s).
        param_guided_timeout, param_loiter_radius: ArduPlane's GUIDED fallback (s, m), to
            predict a vehicle whose link is lost.
        rates_hz: message id -> rate (Hz, sim time) to request.
    """

    lockstep: bool = False
    handshake_timeout_s: float = 10.0
    setpoint_hz: float = 10.0
    heartbeat_hz: float = 1.0
    max_wall_hz: float = 100.0
    probe_interval_s: float = 0.1
    request_timeout_s: float = 0.5
    request_retries: int = 10
    param_airspeed: str = "AIRSPEED_CRUISE"
    param_roll_limit: str = "ROLL_LIMIT_DEG"
    param_fov_half: str = "CAM_FOV_HALF_DEG"
    param_roll_tau: str = "RLL2SRV_TCONST"
    param_roll_rate: str = "RLL2SRV_RMAX"
    param_guided_timeout: str = "GUID_TIMEOUT"
    param_loiter_radius: str = "WP_LOITER_RAD"
    #: GLOBAL_POSITION_INT, ATTITUDE, SYSTEM_TIME, CAMERA_TRACKING_GEO_STATUS, WIND (the
    #: vehicle's own wind estimate: the ground station's only source of the wind).
    rates_hz: tuple[tuple[int, float], ...] = (
        (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0), (mavlink.MAVLINK_MSG_ID_ATTITUDE, 10.0),
        (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0), (mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS, 2.0),
        (mavlink.MAVLINK_MSG_ID_WIND, 2.0))
