"""The ground station on links that lose, duplicate and delay frames (pure, no sockets, no timers)."""

from __future__ import annotations

import math

import numpy as np

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.link.state import LinkState
from gcs_planner.link.vehicle_link import VehicleLink
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import MavlinkCodec, mavlink

ORIGIN = GeoOrigin(48.0, 11.0, 500.0)


def _link() -> tuple[VehicleLink, MavlinkCodec]:
    fleet = KnownFleet(ORIGIN)
    lk = VehicleLink("udp:127.0.0.1:9", fleet)
    lk.sysid, lk.state = 1, LinkState.ACTIVE
    return lk, MavlinkCodec(1, 1)


def _gpi(t_s: float):
    lat, lon, alt = ORIGIN.enu_to_geodetic(100.0, 50.0, 100.0)
    return mavlink.MAVLink_global_position_int_message(
        int(round(t_s * 1000)), int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
        int(round(float(alt) * 1000)), 100000, 3000, 0, 0, 0)


def _fix(east: float):
    lat, lon, _ = ORIGIN.enu_to_geodetic(east, 0.0, 0.0)
    return mavlink.MAVLink_camera_tracking_geo_status_message(
        mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
        500.0, 4.0, 4.0, 5.0, 0.0, 0.0, 1.0, 150.0, math.nan, math.nan)


def test_a_duplicated_fix_is_dropped_and_counted_not_fused_twice():
    lk, veh = _link()
    lk._on_datagram(veh.encode(_gpi(1.0)))
    raw = MavlinkCodec(1, 100).encode(_fix(10.0))  # from the camera component
    lk._on_datagram(raw)
    lk._on_datagram(raw)  # the link duplicated it (same sequence number)
    assert lk.fleet.detections == 1 and len(lk.fleet.drain_fixes()) == 1
    assert lk.duplicates_dropped == 1
    q = lk.quality
    assert q.duplicates == 1 and q.lost == 0 and q.received == 2


def test_lost_frames_show_as_sequence_gaps_in_the_link_quality():
    lk, veh = _link()
    frames = [veh.encode(_gpi(0.1 * i)) for i in range(20)]
    for i, raw in enumerate(frames):
        if i % 4 != 1:  # every fourth frame lost
            lk._on_datagram(raw)
    q = lk.quality
    assert q.lost == 5 and q.received == 15 and math.isclose(q.loss, 0.25)


def test_a_late_fix_is_stamped_with_the_telemetry_before_it_not_its_arrival():
    fleet = KnownFleet(ORIGIN)
    fleet.on_time(1, 1000, 0.0)
    fleet.on_time(1, 2000, 1.0)  # sim rate 1
    # the fix arrives (wall) 5 s after the report of t = 2 s: the clock reads 3 s by then (it
    # stops 1 s ahead of the last report), but the fix came right after that report on the
    # link: it belongs with t = 2 s
    assert fleet.tracks[1].clock.now(6.0) == 3.0
    fix = fleet.on_tracking(1, _fix(10.0), 6.0)
    assert fix is not None and fix.t_s == 2.0


def test_fixes_reach_the_estimator_sorted_by_their_time():
    fleet = KnownFleet(ORIGIN)
    fleet.on_time(2, 3000, 0.0)
    fleet.on_tracking(2, _fix(30.0), 0.0)  # a vehicle ahead in the queue...
    fleet.on_time(1, 2000, 0.0)
    fleet.on_tracking(1, _fix(20.0), 0.0)  # ...then an older fix from another link
    fleet.on_time(1, 1500, 0.0)  # a reordered, older report does not move the stamp back
    fleet.on_tracking(1, _fix(21.0), 0.0)
    fixes = fleet.drain_fixes()
    assert [(f.sysid, f.t_s) for f in fixes] == [(1, 2.0), (1, 2.0), (2, 3.0)]
    assert fleet.drain_fixes() == []


def _lossy_arrivals(rng: np.random.Generator, t_end: float, loss: float, delay_s: float, rate: float):
    """(wall arrival, sim time) of 10 Hz reports through a lossy, delaying link at sim rate ``rate``."""
    out = []
    for k in range(int(t_end * 10)):
        t = 0.1 * k
        if rng.random() >= loss:
            out.append(((t + delay_s) / rate, t))
    return out


def test_silence_timeout_tolerates_30_percent_loss_with_0_3_s_delay():
    for seed, rate in ((1, 1.0), (2, 4.0), (3, 8.0)):
        fleet = KnownFleet(ORIGIN, silence_s=2.5)
        arrivals = _lossy_arrivals(np.random.default_rng(seed), 120.0, 0.3, 0.3, rate)
        i = 0
        wall = arrivals[0][0]  # from the first report on
        last_wall = arrivals[-1][0]
        false_loss = 0
        while wall <= last_wall:
            while i < len(arrivals) and arrivals[i][0] <= wall:
                w, t = arrivals[i]
                fleet.heard(1, w)
                fleet.on_time(1, int(round(t * 1000)), w)
                i += 1
            false_loss += fleet.is_silent(1, wall)
            wall += 0.01 / rate
        assert false_loss == 0, (seed, rate)
        # ...and real silence is still declared: 2.5 s of sim time after the last report
        assert not fleet.is_silent(1, last_wall + 2.4 / rate)
        assert fleet.is_silent(1, last_wall + 2.6 / rate)


def test_lockstep_silence_tolerates_30_percent_loss_with_0_3_s_delay():
    fleet = KnownFleet(ORIGIN, silence_s=2.5)
    rng = np.random.default_rng(7)
    arrivals = _lossy_arrivals(rng, 120.0, 0.3, 0.3, 1.0)
    i = 0
    for k in range(1, 121):  # each acknowledged horizon: what was due by then has arrived
        while i < len(arrivals) and arrivals[i][0] <= k:
            fleet.heard(1, 0.0)
            fleet.on_time(1, int(round(arrivals[i][1] * 1000)), 0.0)
            i += 1
        fleet.pin_time(float(k))
        assert not fleet.is_silent(1, 1e9), k  # the wall clock plays no part
    last = arrivals[-1][1]
    fleet.pin_time(last + 2.5)
    assert not fleet.is_silent(1, 0.0)
    fleet.pin_time(last + 2.6)
    assert fleet.is_silent(1, 0.0)
