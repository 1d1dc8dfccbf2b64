"""Behind --autopilot with a pointable scenario: each camera turns toward its autopilot's own mount."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.endpoints import parse_endpoint
from protocol.gimbal import pointing_quaternion
from protocol.mavlink_codec import mavlink
from sim_vehicle.bridge.fleet import BridgeFleet
from sim_vehicle.config import SimConfig
from sim_vehicle.scenario import load_scenario
from tests.helpers.fleet import FakeTransport
from tests.unit.sim_vehicle.bridge.test_autopilot_bridge import Autopilot, _sim_state, heartbeat
from uavworld.camera import NADIR_PITCH, boresight

#: What ArduPlane SITL (4.7.0-dev, MNT1_TYPE 1) sends for its mount: component 1, gimbal_device_id 1,
#: flags ROLL_LOCK | PITCH_LOCK | YAW_IN_VEHICLE_FRAME (44), the yaw from the heading.
FLAGS_ARDUPILOT = 44


def fleet_for(name: str) -> tuple[BridgeFleet, Autopilot]:
    fleet = BridgeFleet(SimConfig(scenario=load_scenario(name), count=1,
                                  autopilots=(parse_endpoint("tcp:127.0.0.1:5762"),)))
    ap = Autopilot()
    b = fleet.bridges[0]
    b.ap_write, b.udp, b.unix_clock = ap.write, FakeTransport(), (lambda: 1.8e9)
    b.connected(0.0)
    b.on_autopilot_bytes(ap.frame(heartbeat()), 0.0)
    fleet.start()
    return fleet, ap


def fly(fleet: BridgeFleet, ap: Autopilot, seconds: float, mount: object | None, heading: float = 1.5) -> list:
    """Feed 20 Hz truth (and the mount status) for ``seconds``; the world's pointing after each tick."""
    b, w = fleet.bridges[0], fleet.world
    out = []
    lat, lon, alt = (float(v) for v in fleet.origin.enu_to_geodetic(700.0, 700.0, 200.0))
    start = round(w.t_s / 0.05) * 0.05
    for k in range(int(seconds * 20)):
        now = start + k * 0.05
        msgs = [mavlink.MAVLink_attitude_message(round((100.0 + now) * 1000), 0.0, 0, heading, 0, 0, 0),
                _sim_state(lat, lon, alt, heading)]
        if mount is not None:
            msgs.append(mount)
        b.on_autopilot_bytes(b"".join(ap.frame(m) for m in msgs), now)
        while w.t_s + w.dt_phys <= now + 1e-9:
            fleet.tick()
            out.append(w.pointing()[0].copy())
    return out


def mount_status(yaw_rel: float, pitch: float, flags: int = FLAGS_ARDUPILOT) -> object:
    return mavlink.MAVLink_gimbal_device_attitude_status_message(
        0, 0, 1000, flags, list(pointing_quaternion(yaw_rel, pitch)), math.nan, math.nan, math.nan, 0,
        math.nan, math.nan, 1)


def test_the_camera_follows_the_autopilots_mount_within_the_slew_rate() -> None:
    fleet, ap = fleet_for("downtown-pointable")
    track = fly(fleet, ap, 3.0, mount_status(math.radians(30.0), math.radians(-40.0)))
    b = fleet.bridges[0]
    assert b.mount is not None and b.mount[2]  # the yaw is the vehicle's frame
    yaw, pitch = track[-1]
    assert math.degrees(pitch) == pytest.approx(-40.0, abs=1e-4)
    assert math.degrees(yaw) == pytest.approx(math.degrees(1.5) + 30.0, abs=1e-4)  # heading + 30 deg
    rate = math.radians(load_scenario("downtown-pointable").sensor.slew_rate_dps)
    for a, c in zip(track, track[1:], strict=False):
        turn = math.acos(float(np.clip(boresight(*a) @ boresight(*c), -1.0, 1.0)))
        assert turn <= rate * fleet.world.dt_phys + 1e-9
    # beyond the scenario's tilt limit (60 deg): as far as it goes
    track = fly(fleet, ap, 2.0, mount_status(0.0, math.radians(-5.0)))
    assert math.degrees(track[-1][1]) == pytest.approx(-30.0)
    # a broken status is counted and changes nothing
    bad = mavlink.MAVLink_gimbal_device_attitude_status_message(0, 0, 1000, 44, [2.0, 0, 0, 0], 0, 0, 0, 0, 0, 0, 1)
    before = fleet.world.pointing()[0].copy()
    fly(fleet, ap, 0.5, bad)
    assert b.mount_rejected > 0
    np.testing.assert_allclose(fleet.world.pointing()[0], before, atol=1e-12)


def test_a_nadir_scenario_ignores_the_mount() -> None:
    fleet, ap = fleet_for("downtown")
    fly(fleet, ap, 1.0, mount_status(0.5, math.radians(-40.0)))
    np.testing.assert_array_equal(fleet.world.pointing(), [[0.0, NADIR_PITCH]])
