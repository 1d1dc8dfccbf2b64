"""protocol.gimbal: request parsing and validation, limits, and the messages on the wire."""

from __future__ import annotations

import math

import pytest

from protocol import gimbal as gp
from protocol.mavlink_codec import MavlinkCodec, mavlink

ml = mavlink
DOWN = -0.5 * math.pi


def long(cmd: int, *params: float) -> object:
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    return ml.MAVLink_command_long_message(1, 1, cmd, 0, *p)


def test_pitchyaw_frames_rates_and_neutral() -> None:
    earth = gp.parse_pitchyaw(long(ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -45.0, 90.0, math.nan, math.nan,
                                   ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK))
    assert earth == gp.PointAngles(math.radians(-45.0), math.radians(90.0), None, None, True)
    follow = gp.parse_pitchyaw(long(ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -45.0, 10.0, math.nan, math.nan, 0))
    assert isinstance(follow, gp.PointAngles) and not follow.yaw_earth
    # the newer frame flags win over YAW_LOCK
    veh = gp.parse_pitchyaw(long(ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -45.0, 10.0, math.nan, math.nan,
                                 ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK | ml.GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME))
    assert isinstance(veh, gp.PointAngles) and not veh.yaw_earth
    rates = gp.parse_pitchyaw(long(ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, math.nan, math.nan, 5.0, -10.0, 0))
    assert rates == gp.PointAngles(None, None, math.radians(5.0), math.radians(-10.0), False)
    assert gp.parse_pitchyaw(long(ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -45.0, 0.0, 0, 0,
                                  ml.GIMBAL_MANAGER_FLAGS_NEUTRAL)) == gp.Neutral()
    nothing = long(ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, math.nan, math.nan, math.nan, math.nan, 0)
    assert gp.parse_pitchyaw(nothing) is None  # every value NaN: no change (a region of interest stays)
    with pytest.raises(gp.GimbalRequestError) as err:
        gp.parse_pitchyaw(long(ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -45.0, 0.0, 0, 0, 0, 0, 1.0))
    assert err.value.result == ml.MAV_RESULT_DENIED  # device 1: not ours (154)


def test_limits_of_a_pointable_and_a_fixed_gimbal() -> None:
    pointable, fixed = gp.limits_for(True, math.radians(60.0)), gp.limits_for(False, math.radians(60.0))
    assert not pointable.fixed and fixed.fixed
    assert (pointable.pitch_min, pointable.pitch_max) == pytest.approx((DOWN, math.radians(-30.0)))
    gp.check_limits(gp.PointAngles(math.radians(-30.0), 3.0), pointable)
    gp.check_limits(gp.PointAngles(DOWN, 0.0), fixed)
    gp.check_limits(gp.PointAngles(None, None, 0.0, 0.0), fixed)
    for req, lim in ((gp.PointAngles(math.radians(-29.0), 0.0), pointable), (gp.PointAngles(DOWN, 0.5), fixed),
                     (gp.PointAngles(None, None, 0.1, 0.0), fixed), (gp.PointAngles(math.radians(-60.0), 0.0), fixed)):
        with pytest.raises(gp.GimbalRequestError):
            gp.check_limits(req, lim)


def test_configure_follows_the_control_id_rules() -> None:
    me, other = (255, 190), (250, 1)
    cfg = ml.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE
    assert gp.parse_configure(long(cfg, -2, -2, -1, -1), me, ((0, 0), other)) == (me, other)
    assert gp.parse_configure(long(cfg, -3, -3, -3, -3), me, (me, other)) == ((0, 0), other)  # only mine removed
    assert gp.parse_configure(long(cfg, 7, 8, 0, 0), me, (me, other)) == ((7, 8), (0, 0))
    with pytest.raises(gp.GimbalRequestError):
        gp.parse_configure(long(cfg, math.nan, 0, 0, 0), me, ((0, 0), (0, 0)))


def test_roi_and_mount_parsing() -> None:
    ci = ml.MAVLink_command_int_message(1, 1, ml.MAV_FRAME_GLOBAL_INT, ml.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0,
                                        0, 0, 0, 0, 473977420, 85455940, 500.0)
    assert gp.parse_roi_location(ci) == gp.PointLocation(47.397742, 8.545594, 500.0, "amsl")
    lg = gp.parse_roi_location(long(ml.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 47.4, 8.5, 2.0))
    assert not lg.amsl and lg.alt_m == 2.0
    pt = gp.parse_mount_control(long(ml.MAV_CMD_DO_MOUNT_CONTROL, 0, 0, 0, 3.0, 473977420, 85455940,
                                     ml.MAV_MOUNT_MODE_GPS_POINT))
    assert isinstance(pt, gp.PointLocation) and pt.lat_deg == pytest.approx(47.397742, abs=1e-5)
    with pytest.raises(gp.GimbalRequestError):
        gp.parse_mount_control(long(ml.MAV_CMD_DO_MOUNT_CONTROL, -30, 10, 0, 0, 0, 0,
                                    ml.MAV_MOUNT_MODE_MAVLINK_TARGETING))  # roll: the gimbal has no roll axis
    with pytest.raises(gp.GimbalRequestError):  # a mode this gimbal does not have
        gp.parse_mount_control(long(ml.MAV_CMD_DO_MOUNT_CONTROL, 0, 0, 0, 0, 0, 0, ml.MAV_MOUNT_MODE_SYSID_TARGET))


def test_set_pitchyaw_message_and_bad_quaternions() -> None:
    msg = ml.MAVLink_gimbal_manager_set_pitchyaw_message(1, 1, ml.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME, 0,
                                                          -1.0, 2.0, math.nan, math.nan)
    assert gp.parse_set_pitchyaw(msg) == gp.PointAngles(-1.0, 2.0, None, None, True)
    nothing = ml.MAVLink_gimbal_manager_set_pitchyaw_message(1, 1, 0, 0, *[math.nan] * 4)
    assert gp.parse_set_pitchyaw(nothing) is None
    for q in ([0.5, 0.5, 0.5, 0.4], [math.inf, 0, 0, 0]):
        with pytest.raises(gp.GimbalRequestError):
            gp.quaternion_pointing(q)


def test_messages_encode_with_the_fields_the_spec_names() -> None:
    codec, rx = MavlinkCodec(1, gp.GIMBAL_COMPID), MavlinkCodec(255, 190)
    lim = gp.limits_for(True, math.radians(60.0))
    msgs = [gp.device_attitude_status(1.5, 0.5, -1.0, flags=ml.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME),
            gp.manager_information(1.5, lim), gp.device_information(1.5, lim, uid=3),
            gp.manager_status(1.5, 0, (255, 190), (0, 0)), gp.device_heartbeat()]
    out = [m for msg in msgs for m in rx.parse(codec.encode(msg))]
    assert [m.get_type() for m in out] == ["GIMBAL_DEVICE_ATTITUDE_STATUS", "GIMBAL_MANAGER_INFORMATION",
                                           "GIMBAL_DEVICE_INFORMATION", "GIMBAL_MANAGER_STATUS", "HEARTBEAT"]
    assert gp.quaternion_pointing(out[0].q) == pytest.approx((0.5, -1.0), abs=1e-6)
    assert out[0].time_boot_ms == 1500 and out[1].gimbal_device_id == gp.GIMBAL_COMPID
    assert out[2].cap_flags2 & ml.GIMBAL_DEVICE_CAP_FLAGS_CAN_POINT_LOCATION_GLOBAL
