"""One fleet time base over autopilots with their own clocks (ArduPilot SITL instances), pure."""

from __future__ import annotations

import pytest

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.fleet.vehicle_clock import SAME_CLOCK_S
from protocol.frames import GeoOrigin

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
RATE = 4.0


def _feed(f: KnownFleet, boots: dict[int, float], wall0: float, n: int, jitter=lambda k, s: 0.0) -> float:
    """Reports every 0.025 s of wall time; vehicle s's clock reads boots[s] + RATE * wall."""
    wall = wall0
    for k in range(n):
        wall = wall0 + 0.025 * k
        for s, b in boots.items():
            w = wall + jitter(k, s)
            f.heard(s, w)
            f.on_time(s, int(round((b + RATE * (w - wall0)) * 1000)), w)
    return wall


def test_separate_clocks_are_put_on_one_fleet_time_base():
    f = KnownFleet(ORIGIN)
    wall = _feed(f, {1: 100.0, 2: 99.2, 3: 99.5}, 0.0, 200)  # 0.8 s and 0.5 s behind vehicle 1
    t1 = f.tracks[1].clock.now(wall)
    assert f.tracks[2].clock.offset_s == pytest.approx(0.8, abs=0.01)
    assert f.tracks[3].clock.offset_s == pytest.approx(0.5, abs=0.01)
    for s in (2, 3):
        assert f.tracks[s].clock.now(wall) == pytest.approx(t1, abs=0.01)
        assert f.tracks[s].rx_sim_s == pytest.approx(f.tracks[1].rx_sim_s, abs=0.01)  # report times too
    assert f.now(wall) == pytest.approx(t1)


def test_one_simulators_vehicles_keep_one_clock_despite_arrival_jitter():
    f = KnownFleet(ORIGIN)
    _feed(f, {1: 10.0, 2: 10.0}, 0.0, 200, jitter=lambda k, s: 0.004 * ((k * 7 + s) % 3 - 1))
    assert abs(f.tracks[2].clock.offset_raw_s) < SAME_CLOCK_S and f.tracks[2].clock.offset_s == 0.0


def test_the_fleet_time_goes_on_when_the_reference_autopilot_restarts():
    f = KnownFleet(ORIGIN)
    wall = _feed(f, {1: 300.0, 2: 299.4}, 0.0, 100)
    before = f.now(wall)
    # vehicle 1 (the base) restarts: its clock starts again near 0, vehicle 2 goes on
    wall2 = wall + 0.025
    f.heard(2, wall2)
    f.on_time(2, int(round((299.4 + RATE * wall2) * 1000)), wall2)
    f.heard(1, wall2)
    f.on_time(1, 1500, wall2)
    c1 = f.tracks[1].clock
    assert c1.restarts == 1 and c1.offset_known
    assert c1.now(wall2) == pytest.approx(before + RATE * 0.025, abs=0.05)  # realigned to vehicle 2
    assert f.tracks[1].rx_sim_s == pytest.approx(before + RATE * 0.025, abs=0.05)
    assert f.now(wall2) == pytest.approx(before + RATE * 0.025, abs=0.05)


def test_lockstep_pins_every_clock_without_offsets():
    f = KnownFleet(ORIGIN)
    _feed(f, {1: 10.0, 2: 9.0}, 0.0, 50)
    f.pin_time(20.0)
    for s in (1, 2):
        assert f.tracks[s].clock.now(123.0) == 20.0 and f.tracks[s].clock.to_fleet(19.9) == 19.9


def test_the_offset_is_continuous_through_the_same_clock_band():
    from gcs_planner.fleet.vehicle_clock import VehicleClock

    c = VehicleClock()
    got = []
    for k in range(0, 301):
        c.offset_raw_s = 0.15 - 0.001 * k  # an estimate drifting from 0.15 s to -0.15 s
        got.append(c.offset_s)
    assert got[0] == pytest.approx(0.15) and got[-1] == pytest.approx(-0.15)
    assert max(abs(a - b) for a, b in zip(got, got[1:])) <= 0.0031  # no jump (slope at most 3)
    assert all(v == 0.0 for v, k in zip(got, range(301)) if abs(0.15 - 0.001 * k) <= SAME_CLOCK_S)
