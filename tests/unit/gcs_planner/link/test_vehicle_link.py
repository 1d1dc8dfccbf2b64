"""Pure parts of the ground station: sim clock, fleet conversions, silence, link states, summary, tlog."""

from __future__ import annotations

import math
import os
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.fleet.vehicle_clock import VehicleClock
from gcs_planner.link.state import TRANSITIONS, LinkState
from gcs_planner.link.tlog import TlogWriter
from gcs_planner.summary import LinkEvent, build_summary, format_summary
from protocol.frames import GeoOrigin

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


def test_sim_clock_estimates_the_speedup_and_extrapolates():
    c = VehicleClock()
    assert not c.settled and c.rate == 1.0
    c.update(boot_s=10.0, wall_s=100.0)
    c.update(boot_s=10.04, wall_s=100.01)
    assert not c.settled  # 10 ms of reports: too short to measure the rate
    for k in range(20):  # sim advances 4x faster than wall
        c.update(boot_s=10.0 + 0.4 * k, wall_s=100.0 + 0.1 * k)
    assert c.settled and c.rate == pytest.approx(4.0)
    assert c.now(100.0 + 1.9 + 0.2) == pytest.approx(10.0 + 7.6 + 0.8)
    assert c.now(100.0 + 1.9 + 0.5) == pytest.approx(10.0 + 7.6 + 1.0)  # stops 1 s ahead of the last report
    assert c.wall_for(20.0, 100.0 + 1.9) == pytest.approx((20.0 - 17.6) / 4.0)
    c.update(boot_s=0.5, wall_s=103.0)  # a restarted simulator: clock starts over
    assert c.restarts == 1 and c.now(103.0) == pytest.approx(0.5) and not c.settled


def _gpi(t_ms, e, n, up, ve=0.0, vn=30.0):
    lat, lon, alt = ORIGIN.enu_to_geodetic(e, n, up)
    return SimpleNamespace(time_boot_ms=t_ms, lat=int(round(float(lat) * 1e7)), lon=int(round(float(lon) * 1e7)),
                           alt=int(round(float(alt) * 1000)), vx=int(vn * 100), vy=int(ve * 100))


def _att(t_ms, roll=0.0, yaw=0.0):
    return SimpleNamespace(time_boot_ms=t_ms, roll=roll, yaw=yaw, yawspeed=0.0)


def _ready(fleet, sysid):
    tr = fleet.track(sysid)
    tr.airspeed_mps, tr.roll_limit_rad, tr.tan_fov = 30.0, math.radians(45), 1.0
    return tr


def test_global_position_becomes_local_enu_and_predicts_straight_flight():
    f = KnownFleet(ORIGIN)
    _ready(f, 1)
    f.on_global_position(1, _gpi(10_000, 300.0, 400.0, 200.0), wall_s=1.0)
    f.on_attitude(1, _att(10_000, 0.0, 0.0), wall_s=1.0)
    tr = f.tracks[1]
    assert (tr.east, tr.north, tr.alt_m) == pytest.approx((300.0, 400.0, 200.0), abs=0.05)
    (obs,) = f.predict(10.5, [1])  # 0.5 s ahead, heading north at 30 m/s, wings level
    assert (obs.east, obs.north) == pytest.approx((300.0, 415.0), abs=0.1)
    assert obs.airspeed_mps == 30.0 and obs.tan_fov == 1.0


def test_predict_follows_the_commanded_roll_through_the_roll_response():
    f = KnownFleet(ORIGIN)
    tr = _ready(f, 1)
    tr.roll_tau_s, tr.roll_rate_rps = 0.25, math.radians(90)
    f.on_global_position(1, _gpi(0, 0.0, 0.0, 200.0), wall_s=1.0)
    f.on_attitude(1, _att(0, 0.0, 0.0), wall_s=1.0)
    (obs,) = f.predict(1.0, [1], roll_at=lambda sid, t: math.radians(30))
    assert obs.roll_rad == pytest.approx(math.radians(30), abs=math.radians(2))
    assert obs.yaw_rad > 0.1 and obs.east > 0.5  # turned right (clockwise), drifted east


def test_tracking_fix_to_target_fix_and_detected_time_bins():
    f = KnownFleet(ORIGIN, sample_time_s=1.0)
    f.on_time(2, 5_300, wall_s=1.0)
    lat, lon, alt = ORIGIN.enu_to_geodetic(120.0, -40.0, 0.0)
    msg = SimpleNamespace(tracking_status=1, lat=int(float(lat) * 1e7), lon=int(float(lon) * 1e7), alt=float(alt),
                          h_acc=5.0, vel_n=2.0, vel_e=-1.0, vel_acc=1.0)
    fix = f.on_tracking(2, msg, wall_s=1.0)
    assert fix is not None and fix.sysid == 2 and fix.t_s == pytest.approx(5.3)
    assert fix.position == pytest.approx([120.0, -40.0], abs=0.05)
    assert fix.velocity == pytest.approx([-1.0, 2.0]) and fix.h_acc_m == 5.0
    assert f.on_tracking(2, SimpleNamespace(**{**vars(msg), "tracking_status": 0}), 1.0) is None  # idle: no fix
    assert f.on_tracking(2, SimpleNamespace(**{**vars(msg), "lat": float("nan")}), 1.0) is None  # garbage: dropped
    assert f.detected_time_s() == 1.0 and len(f.drain_fixes()) == 1 and f.drain_fixes() == []


def test_silence_is_measured_in_sim_time_at_the_observed_speedup():
    f = KnownFleet(ORIGIN, silence_s=2.5)
    for k in range(30):
        f.on_time(1, int((10.0 + 0.4 * k) * 1000), wall_s=100.0 + 0.1 * k)
        f.heard(1, 100.0 + 0.1 * k)
    last = 100.0 + 2.9
    assert not f.is_silent(1, last + 0.6)  # 2.4 s of sim time at 4x
    assert f.is_silent(1, last + 0.65)  # 2.6 s of sim time


def test_min_separation_is_the_closest_approach_between_reports():
    # Head-on, 1 s between reports: at the reports they are 300 m and 60 m apart (same sign: before
    # the crossing), then 180 m past it; between reports they pass within 5 m (the lateral offset).
    f = KnownFleet(ORIGIN)
    for k, (n1, n2) in enumerate([(0.0, 300.0), (120.0, 180.0), (240.0, 60.0)]):
        f.on_global_position(1, _gpi(10_000 + 500 * k, 0.0, n1, 200.0, vn=240.0), 1.0)
        f.on_global_position(2, _gpi(10_000 + 500 * k, 5.0, n2, 200.0, vn=-240.0), 1.0)
    assert f.min_separation_m == pytest.approx(5.0, abs=0.05)
    t, a, b = f.min_separation_at
    assert (a, b) == (1, 2) and t == pytest.approx(10.625, abs=1e-3)  # 300 m closed at 480 m/s


def test_min_separation_interpolates_reports_at_different_instants():
    # Vehicle 2 reports 0.05 s after vehicle 1; both fly east at 30 m/s, 80 m apart north:
    # every closest approach is 80 m, whatever the instants.
    f = KnownFleet(ORIGIN)
    for k in range(5):
        f.on_global_position(1, _gpi(10_000 + 100 * k, 3.0 * k, 0.0, 200.0, ve=30.0, vn=0.0), 1.0)
        f.on_global_position(2, _gpi(10_050 + 100 * k, 1.5 + 3.0 * k, 80.0, 200.0, ve=30.0, vn=0.0), 1.0)
    assert f.min_separation_m == pytest.approx(80.0, abs=0.05)
    assert f.separation.pairs_checked >= 7


def test_min_separation_does_not_bridge_an_outage_or_a_restart():
    f = KnownFleet(ORIGIN)
    f.on_global_position(1, _gpi(10_000, 0.0, 0.0, 200.0), 1.0)
    f.on_global_position(2, _gpi(10_000, 0.0, 500.0, 200.0), 1.0)
    f.on_global_position(1, _gpi(15_000, 0.0, 1000.0, 200.0), 1.0)  # 5 s later: not interpolated
    f.on_global_position(2, _gpi(15_000, 0.0, 500.0, 200.0), 1.0)
    assert f.separation.gaps == 2 and f.min_separation_m == math.inf
    f.on_global_position(2, _gpi(1_000, 0.0, 0.0, 200.0), 1.0)  # restarted: its clock went back
    f.on_global_position(2, _gpi(1_100, 0.0, 3.0, 200.0), 1.0)  # on a clock vehicle 1 never had
    assert f.min_separation_m == math.inf


def test_time_in_view_counts_the_run_from_the_first_decision():
    f = KnownFleet(ORIGIN, sample_time_s=1.0)
    f.fix_times = [5.2, 40.0, 40.6, 41.0, 41.9, 149.0, 151.0]
    # first decision at 40.5, end at 150: intervals [40.5, 41.5) and [41.5, 42.5) and [148.5, 149.5)
    assert f.detected_time_s(150.0, 40.5) == pytest.approx(3.0)
    assert f.detected_time_s(None, 40.5) == pytest.approx(4.0)


def test_link_transitions_are_named_and_closed():
    assert TRANSITIONS[("identified", LinkState.CONNECTING)] is LinkState.CONFIGURING
    assert TRANSITIONS[("pilot_took_over", LinkState.ACTIVE)] is LinkState.PILOT
    assert TRANSITIONS[("handed_back", LinkState.PILOT)] is LinkState.ACTIVE
    assert TRANSITIONS[("heard_again", LinkState.LOST)] is LinkState.CONFIGURING
    for s in (LinkState.CONFIGURING, LinkState.ENGAGING, LinkState.ACTIVE, LinkState.PILOT):
        assert TRANSITIONS[("lost", s)] is LinkState.LOST
    assert ("lost", LinkState.CONNECTING) not in TRANSITIONS  # never heard: cannot be lost
    assert ("pilot_took_over", LinkState.ENGAGING) not in TRANSITIONS  # our own mode change is no takeover


@pytest.mark.parametrize("bad", ["udp:127.0.0.1", "udp::14560", "udp:h:99999", "14560", "serial:/dev/tty:1"])
def test_vehicle_addresses_go_through_the_one_parser(bad):
    from gcs_planner.__main__ import build_parser, config_from_args

    args = build_parser().parse_args(["--scenario", "urban1", "--vehicles",
                                      "tcp:127.0.0.1:5762, udpin:0.0.0.0:14550,udpout:localhost:14560"])
    assert config_from_args(args).vehicles == ("tcp:127.0.0.1:5762", "udpin:0.0.0.0:14550", "udp:localhost:14560")
    with pytest.raises(ValueError, match="expected an address like tcp:|port out of range"):
        config_from_args(build_parser().parse_args(["--scenario", "urban1", "--vehicles", bad]))
    with pytest.raises(ValueError, match="--out routes to a tool listening on UDP"):
        config_from_args(build_parser().parse_args(["--scenario", "urban1", "--out", "tcp:127.0.0.1:5762"]))


def test_summary_percentiles_events_and_text():
    ev = [LinkEvent("lost", 2, 40.0, 10.0), LinkEvent("regained", 2, 60.0, 15.0)]
    s = build_summary(method="cro", scenario="urban1", seed=0, duration_s=100.0, sim_time_s=100.0, wall_time_s=25.0,
                      decision_s=[0.01 * k for k in range(1, 101)], target_detected_s=91.0, detections=180,
                      min_separation_m=70.0, min_separation_at=(12.0, 1, 3), vehicles=[], events=ev,
                      setpoints_sent=3000, rejected_frames=0, frames_rx=1, frames_tx=1, skipped_decisions=0)
    assert s.decisions == 100 and s.decision_ms_median == pytest.approx(505.0) and s.decision_ms_p95 > 940
    assert s.vehicles_lost == [2] and s.vehicles_regained == [2]
    text = format_summary(s)
    assert "91 s (no decision made)" in text and "70.0 m at t=12.0 s, uav1-uav3" in text and "lost: [2]" in text
    s2 = build_summary(method="cro", scenario="urban1", seed=0, duration_s=100.0, sim_time_s=None, wall_time_s=2.0,
                       decision_s=[], target_detected_s=0.0, detections=0, min_separation_m=math.inf,
                       min_separation_at=None, vehicles=[{"url": "tcp:127.0.0.1:5762", "sysid": None}],  # type: ignore[list-item]
                       events=[], setpoints_sent=0, rejected_frames=0, frames_rx=0, frames_tx=0,
                       skipped_decisions=0, run_span_s=None)
    text2 = format_summary(s2)
    assert "nan" not in text2 and "uavNone" not in text2 and "no vehicle answered in 2.0 s wall" in text2
    assert "link of tcp:127.0.0.1:5762: nothing received (0 frame(s) sent)" in text2


def test_run_span_counts_from_the_first_decision_to_the_end():
    from gcs_planner.summary import run_span_s

    assert run_span_s(50.0, 150.0, 150.2) == pytest.approx(100.0)  # "98 s of 150 s" was from the boot
    assert run_span_s(301.0, 361.0, 361.1) == pytest.approx(60.0)
    assert run_span_s(50.0, 150.0, 90.0) == pytest.approx(40.0)  # stopped early
    assert run_span_s(None, None, 90.0) is None


def test_tlog_is_read_back_by_pymavlink(tmp_path):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from protocol.mavlink_codec import MavlinkCodec, mavlink

    codec = MavlinkCodec(255, 190)
    path = tmp_path / "x.tlog"
    w = TlogWriter(path)
    frames = [codec.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)) for _ in range(3)]
    for i, raw in enumerate(frames):
        w.write(raw, unix_s=1.7e9 + i)
    w.close()
    data = path.read_bytes()
    assert struct.unpack(">Q", data[:8])[0] == int(1.7e9 * 1e6) and data[8:8 + len(frames[0])] == frames[0]
    conn = mavutil.mavlink_connection(str(path))
    got = []
    while (m := conn.recv_match()) is not None:
        got.append(m)
    assert [m.get_type() for m in got] == ["HEARTBEAT"] * 3
    assert [m._timestamp for m in got] == pytest.approx([1.7e9, 1.7e9 + 1, 1.7e9 + 2])
    assert np.all(np.diff([m._timestamp for m in got]) > 0)
