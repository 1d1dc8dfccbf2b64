"""The take-off sequence without an autopilot (tools.ardupilot.takeoff, tools.ardupilot.link).

:class:`TakeoffSequence` is fed a :class:`VehicleState` as ArduPlane would fill it; the link is
tried against a loopback TCP server standing in for a SITL serial port.
"""

from __future__ import annotations

import socket
import time

import pytest

from protocol.arduplane import MODE_GUIDED
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import MavlinkCodec, mavlink
from tools.ardupilot.link import HEARTBEAT_PERIOD_SIM_S, LinkClosedError, SitlLink, VehicleState
from tools.ardupilot.takeoff import (
    ARM_FORCE_CODE,
    MODE_TAKEOFF,
    TakeoffError,
    TakeoffSequence,
    TakeoffStep,
    TakeoffTarget,
    TakeoffTimeouts,
)

LAT, LON = 47.397742, 8.545594
TARGET = TakeoffTarget(sysid=2, lat_deg=LAT, lon_deg=LON, alt_m=200.0, radius_m=150.0, takeoff_alt_m=200.0)


def _at(east: float, north: float) -> tuple[float, float]:
    lat, lon, _ = GeoOrigin(LAT, LON, 0.0).enu_to_geodetic(east, north, 0.0)
    return float(lat), float(lon)


def _ack(state: VehicleState, command: int, result: int = mavlink.MAV_RESULT_ACCEPTED) -> None:
    state.acks[command] = result


def _airborne(state: VehicleState, alt: float, east: float = 0.0, north: float = 0.0) -> None:
    state.rel_alt_m = alt
    state.lat_deg, state.lon_deg = _at(east, north)


def test_the_whole_sequence_in_order():
    seq, v = TakeoffSequence(TARGET), VehicleState()
    assert seq.advance(v, 2.0) == [] and seq.step is TakeoffStep.WAIT_GPS
    v.gps_in_use = True
    (cmd,) = seq.advance(v, 20.0)
    assert cmd.command == mavlink.MAV_CMD_DO_SET_MODE and cmd.params[1] == MODE_TAKEOFF
    assert seq.advance(v, 20.1) == []  # waits for the ACK
    _ack(v, mavlink.MAV_CMD_DO_SET_MODE)
    (cmd,) = seq.advance(v, 20.2)
    assert cmd.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and cmd.params == (1, ARM_FORCE_CODE)
    _ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert seq.advance(v, 20.3) == [] and seq.step is TakeoffStep.CLIMB
    _airborne(v, 189.0, 100.0, 50.0)
    assert seq.advance(v, 60.0) == []  # not yet at TKOFF_ALT - 10
    _airborne(v, 190.5, 120.0, 60.0)
    (cmd,) = seq.advance(v, 61.0)
    assert cmd.command == mavlink.MAV_CMD_DO_REPOSITION and cmd.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert cmd.params == (-1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 150.0, 0)
    assert (cmd.x, cmd.y, cmd.z) == (round(LAT * 1e7), round(LON * 1e7), 200.0)
    _ack(v, mavlink.MAV_CMD_DO_REPOSITION)
    v.mode = MODE_GUIDED
    assert seq.advance(v, 61.5) == [] and seq.step is TakeoffStep.SETTLE  # 190.5 m: not within 5 m yet
    _airborne(v, 197.0, 0.0, 190.0)
    seq.advance(v, 64.0)
    assert seq.done and seq.result.times_s["done"] == 64.0
    assert seq.result.alt_m == 197.0 and seq.result.distance_m == pytest.approx(190.0, abs=0.5)
    assert list(seq.result.times_s) == ["wait_gps", "set_takeoff", "arm", "climb", "reposition", "settle", "done"]


def _to_settle(seq: TakeoffSequence, v: VehicleState) -> None:
    v.gps_in_use = True
    seq.advance(v, 20.0)
    _ack(v, mavlink.MAV_CMD_DO_SET_MODE)
    seq.advance(v, 20.1)
    _ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    _airborne(v, 195.0, 0.0, 0.0)
    seq.advance(v, 60.0)
    _ack(v, mavlink.MAV_CMD_DO_REPOSITION)
    seq.advance(v, 60.1)
    assert seq.step is TakeoffStep.SETTLE


@pytest.mark.parametrize(("mode", "alt", "north", "done"), [
    (MODE_GUIDED, 200.0, 199.0, True),     # radius 150 + margin 50
    (MODE_GUIDED, 200.0, 201.0, False),    # too far out
    (MODE_GUIDED, 194.0, 150.0, False),    # too low
    (MODE_TAKEOFF, 200.0, 150.0, False),   # not GUIDED
])
def test_hand_over_needs_guided_altitude_and_the_circle(mode, alt, north, done):
    seq, v = TakeoffSequence(TARGET), VehicleState()
    _to_settle(seq, v)
    v.mode = mode
    _airborne(v, alt, 0.0, north)
    seq.advance(v, 70.0)
    assert seq.done is done


def test_a_refused_command_is_retried_then_reported():
    seq, v = TakeoffSequence(TARGET), VehicleState()
    v.gps_in_use = True
    seq.advance(v, 20.0)
    _ack(v, mavlink.MAV_CMD_DO_SET_MODE)
    seq.advance(v, 20.1)
    for attempt in (2, 3):
        _ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_FAILED)
        (cmd,) = seq.advance(v, 20.0 + attempt)
        assert cmd.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    v.texts.append("Arm: Gyros inconsistent")
    _ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_FAILED)
    with pytest.raises(TakeoffError) as exc:
        seq.advance(v, 24.0)
    assert exc.value.sysid == 2 and exc.value.step is TakeoffStep.ARM
    assert "MAV_RESULT_FAILED" in str(exc.value) and "Gyros inconsistent" in str(exc.value)


def test_an_unanswered_command_is_resent_after_the_command_timeout():
    seq, v = TakeoffSequence(TARGET, TakeoffTimeouts(command_s=5.0)), VehicleState()
    v.gps_in_use = True
    seq.advance(v, 20.0)
    assert seq.advance(v, 24.9) == []
    (cmd,) = seq.advance(v, 25.1)
    assert cmd.command == mavlink.MAV_CMD_DO_SET_MODE


@pytest.mark.parametrize(("step", "now"), [(TakeoffStep.WAIT_GPS, 123.0), (TakeoffStep.CLIMB, 20.1 + 301.0)])
def test_a_stuck_step_times_out_in_sim_time_naming_vehicle_and_step(step, now):
    seq, v = TakeoffSequence(TARGET), VehicleState()
    seq.advance(v, 2.0)
    if step is TakeoffStep.CLIMB:
        v.gps_in_use = True
        seq.advance(v, 20.0)
        _ack(v, mavlink.MAV_CMD_DO_SET_MODE)
        seq.advance(v, 20.05)
        _ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
        v.rel_alt_m = 3.0
        seq.advance(v, 20.1)
    assert seq.step is step
    seq.advance(v, now - 2.0)  # just inside the timeout: nothing happens
    with pytest.raises(TakeoffError, match=f"sysid 2: stuck {step.value}: timed out"):
        seq.advance(v, now)


def test_lower_scenario_altitudes_reposition_below_their_takeoff_altitude():
    t = TakeoffTarget(sysid=1, lat_deg=LAT, lon_deg=LON, alt_m=120.0, radius_m=150.0, takeoff_alt_m=120.0)
    assert t.reposition_at_m == 110.0
    high = TakeoffTarget(sysid=1, lat_deg=LAT, lon_deg=LON, alt_m=300.0, radius_m=150.0, takeoff_alt_m=200.0)
    assert high.reposition_at_m == 190.0


# ---------------------------------------------------------------------- the link


def _autopilot_frames(sysid: int) -> MavlinkCodec:
    return MavlinkCodec(system_id=sysid, component_id=mavlink.MAV_COMP_ID_AUTOPILOT1)


def test_state_from_autopilot_messages():
    v = VehicleState()
    v.update(mavlink.MAVLink_heartbeat_message(1, 3, 129, MODE_GUIDED, 4, 3))
    v.update(mavlink.MAVLink_global_position_int_message(5000, int(LAT * 1e7), int(LON * 1e7), 688000, 200500,
                                                         0, 0, 0, 0))
    v.update(mavlink.MAVLink_ekf_status_report_message(0xA7, 0, 0, 0, 0, 0, 0))  # constant position mode
    assert not v.gps_in_use
    v.update(mavlink.MAVLink_ekf_status_report_message(0x33F, 0, 0, 0, 0, 0, 0))
    assert v.gps_in_use and v.armed and v.mode == MODE_GUIDED and v.boot_ms == 5000
    assert v.rel_alt_m == 200.5 and v.lat_deg == pytest.approx(LAT, abs=1e-7)
    text = VehicleState()
    text.update(mavlink.MAVLink_statustext_message(6, b"EKF3 IMU0 is using GPS"))
    assert text.gps_in_use and text.texts == ["EKF3 IMU0 is using GPS"]


@pytest.fixture
def serial_port():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    yield server
    server.close()


def test_link_reads_its_vehicle_keeps_sim_time_and_heartbeats_by_it(serial_port):
    port = serial_port.getsockname()[1]
    link = SitlLink(port, 3, speedup=10.0)
    peer, _ = serial_port.accept()
    ap, other = _autopilot_frames(3), _autopilot_frames(4)
    data = ap.encode(mavlink.MAVLink_system_time_message(0, 40_000)) + other.encode(
        mavlink.MAVLink_system_time_message(0, 99_000))
    peer.sendall(data[:7])  # a frame split across reads
    peer.sendall(data[7:])
    deadline = time.monotonic() + 5
    while link.state.boot_ms is None and time.monotonic() < deadline:
        link.pump(0.1)
    assert link.state.boot_ms == 40_000  # sysid 4 is not ours
    now = link.sim_time_s()
    assert now is not None and 40.0 <= now < 45.0
    assert link.heartbeat_if_due() and not link.heartbeat_if_due()
    time.sleep(HEARTBEAT_PERIOD_SIM_S / 10.0 + 0.02)  # 0.5 sim s at speed-up 10
    assert link.heartbeat_if_due()
    peer.settimeout(5)
    got = MavlinkCodec(system_id=3, component_id=1).parse(peer.recv(4096), datagram=False)
    beats = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert len(beats) == 2 and beats[0].get_srcSystem() == 255 and beats[0].type == mavlink.MAV_TYPE_GCS
    peer.close()
    with pytest.raises(LinkClosedError):
        for _ in range(50):
            link.pump(0.1)
    link.close()


def test_no_ack_at_all_is_reported_as_such():
    seq, v = TakeoffSequence(TARGET, TakeoffTimeouts(command_s=5.0)), VehicleState()
    v.gps_in_use = True
    seq.advance(v, 20.0)
    seq.advance(v, 25.5)
    seq.advance(v, 31.0)
    with pytest.raises(TakeoffError, match="stuck switching to TAKEOFF mode: no COMMAND_ACK after 3 attempts"):
        seq.advance(v, 36.5)
