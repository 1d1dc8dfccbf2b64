"""sim_vehicle.bridge.truth: the autopilots' truth messages in their units, interpolation, clock."""

from __future__ import annotations

import math

import pytest

from protocol.frames import GeoOrigin
from protocol.mavlink_codec import MavlinkCodec, mavlink
from sim_vehicle.bridge.truth import (
    CLOCK_LEAK,
    EXTRAPOLATE_S,
    BootClock,
    TruthMapper,
    TruthTrack,
    sim_state_latlon,
)

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
EAST, NORTH, UP = 300.0, -200.0, 150.0
LAT, LON, ALT = (float(v) for v in ORIGIN.enu_to_geodetic(EAST, NORTH, UP))


def wire(msg):
    """Through the wire, as the bridge receives it (float32 fields, int32 degE7)."""
    (out,) = MavlinkCodec(255, 190).parse(MavlinkCodec(1, 1).encode(msg))
    return out


def attitude(t_ms: int, roll: float = 0.1, yaw: float = 1.0):
    return wire(mavlink.MAVLink_attitude_message(t_ms, roll, 0.02, yaw, 0, 0, 0))


def gpi(t_ms: int, alt_m: float = ALT, lat: float = LAT, lon: float = LON):
    return wire(mavlink.MAVLink_global_position_int_message(t_ms, round(lat * 1e7), round(lon * 1e7),
                                                            round(alt_m * 1000), 0, 0, 0, 0, 0))


def simstate(roll: float = 0.3, yaw: float = -2.5):
    # ardupilotmega SIMSTATE: attitude in rad, lat/lng degE7 int32, no altitude
    return wire(mavlink.MAVLink_simstate_message(roll, 0.05, yaw, 0, 0, -9.8, 0, 0, 0, round(LAT * 1e7),
                                                 round(LON * 1e7)))


def sim_state(lat_int: int, lon_int: int, lat_f: float, lon_f: float, roll: float = -0.2, yaw: float = 3.0):
    q = (1.0, 0.0, 0.0, 0.0)
    return wire(mavlink.MAVLink_sim_state_message(*q, roll, 0.01, yaw, 0, 0, -9.8, 0, 0, 0, lat_f, lon_f, ALT,
                                                  0, 0, 0, 0, 0, lat_int, lon_int))


def test_sim_state_prefers_the_int_fields_then_reads_float_dege7_as_arduplane_sends_it() -> None:
    ints = (round(LAT * 1e7), round(LON * 1e7))
    lat, lon = sim_state_latlon(sim_state(*ints, 0.0, 0.0))
    assert (lat, lon) == pytest.approx((LAT, LON), abs=1e-7)
    lat, lon = sim_state_latlon(sim_state(0, 0, LAT * 1e7, LON * 1e7))  # ArduPlane 4.7: float degE7
    assert (lat, lon) == pytest.approx((LAT, LON), abs=5e-6)  # float32 of degE7: ~0.3 m
    lat, lon = sim_state_latlon(sim_state(0, 0, LAT, LON))  # the definition's degrees
    assert (lat, lon) == pytest.approx((LAT, LON), abs=1e-5)


def test_sim_state_sample_is_local_enu_with_radian_attitude_stamped_by_the_newest_boot_time() -> None:
    m = TruthMapper(ORIGIN, 0.05)
    assert m.feed(attitude(12_340)) is None
    s = m.feed(sim_state(round(LAT * 1e7), round(LON * 1e7), 0.0, 0.0, roll=-0.2, yaw=3.0))
    assert s is not None and s.source == "SIM_STATE" and s.boot_s == pytest.approx(12.34)
    assert (s.east, s.north, s.up) == pytest.approx((EAST, NORTH, UP), abs=0.02)
    assert (s.roll, s.yaw) == pytest.approx((-0.2, 3.0), abs=1e-6)
    # no newer time_boot_ms since: one requested interval later, never the same stamp twice
    s2 = m.feed(sim_state(round(LAT * 1e7), round(LON * 1e7), 0.0, 0.0))
    assert s2 is not None and s2.boot_s == pytest.approx(12.39)


def test_simstate_takes_dege7_ints_and_radians_and_its_height_from_global_position_int() -> None:
    m = TruthMapper(ORIGIN, 0.05)
    assert m.feed(simstate()) is None  # no altitude known yet: no sample
    assert m.feed(gpi(5_000, alt_m=ALT)) is None  # no ATTITUDE yet: no GPI sample either
    s = m.feed(simstate(roll=0.3, yaw=-2.5))
    assert s is not None and s.source == "SIMSTATE" and s.boot_s == pytest.approx(5.0)
    assert (s.east, s.north, s.up) == pytest.approx((EAST, NORTH, UP), abs=0.05)  # mm of alt, degE7
    assert (s.roll, s.pitch, s.yaw) == pytest.approx((0.3, 0.05, -2.5), abs=1e-6)


def test_global_position_int_with_attitude_is_the_fallback_and_no_fix_is_no_position() -> None:
    m = TruthMapper(ORIGIN, 0.05)
    m.feed(attitude(1_000, roll=0.1, yaw=1.0))
    assert m.feed(gpi(1_000, lat=0.0, lon=0.0)) is None  # ArduPlane before its GPS fix
    s = m.feed(gpi(1_100))
    assert s is not None and s.source == "GLOBAL_POSITION_INT" and s.boot_s == pytest.approx(1.1)
    assert (s.east, s.north, s.up, s.roll, s.yaw) == pytest.approx((EAST, NORTH, UP, 0.1, 1.0), abs=0.05)
    nav = wire(mavlink.MAVLink_nav_controller_output_message(-30.0, 0, 0, 0, 0, 0, 0, 0))
    m.feed(nav)
    assert m.roll_demand == pytest.approx(math.radians(-30.0))


def _samples(source: str, times: list[float], east: list[float], yaw: list[float]):
    from sim_vehicle.bridge.truth import TruthSample

    return [TruthSample(t, e, 0.0, 100.0, 0.0, 0.0, y, source) for t, e, y in zip(times, east, yaw)]


def test_track_interpolates_extrapolates_a_second_then_holds_and_prefers_the_best_fresh_source() -> None:
    tr = TruthTrack()
    for s in _samples("SIMSTATE", [1.0, 2.0, 3.0], [0.0, 30.0, 60.0], [3.0, -3.0, -2.9]):
        tr.add(s)
    s, how = tr.state_at(1.5)
    assert how == "interpolated" and s.east == pytest.approx(15.0)
    s, how = tr.state_at(2.5)
    assert s.yaw == pytest.approx(-3.0 + 0.05)  # the short way round through +-pi
    s, how = tr.state_at(1.0 + 2.0 + 0.5)
    assert how == "extrapolated" and s.east == pytest.approx(75.0)
    s, how = tr.state_at(3.0 + EXTRAPOLATE_S + 0.1)
    assert how == "held" and s.east == 60.0
    for s in _samples("SIM_STATE", [2.5, 3.0], [40.0, 61.0], [0.0, 0.0]):
        tr.add(s)
    assert tr.source == "SIM_STATE" and tr.state_at(2.75)[0].east == pytest.approx(50.5)
    for s in _samples("SIMSTATE", [4.0, 5.0], [90.0, 120.0], [0.0, 0.0]):
        tr.add(s)
    assert tr.source == "SIMSTATE"  # SIM_STATE went quiet for more than a second


def test_boot_clock_takes_the_least_delayed_arrival_leaks_and_resets_on_a_reboot() -> None:
    c = BootClock(delay_s=0.1)
    assert c.boot_at(0.0) is None
    c.observe(100.0, 10.0)   # arrived 0 s late
    c.observe(100.5, 10.7)   # arrived 0.2 s late: does not lower the offset
    assert c.offset(10.7) == pytest.approx(90.0 - CLOCK_LEAK * 0.7)
    assert c.boot_at(10.0) == pytest.approx(99.9)
    assert c.observe(3.0, 20.0) is True  # the clock jumped back: a rebooted autopilot
    assert c.offset(20.0) == pytest.approx(-17.0)
