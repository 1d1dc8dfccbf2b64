"""The ground station's per-vehicle sim clock never goes back for increasing wall time (pure)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.fleet.vehicle_clock import MAX_AHEAD_S, SLEW_FRACTION, VehicleClock
from protocol.frames import GeoOrigin

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
RATE = 4.0


def _settled(rate: float = RATE, n: int = 40, period: float = 0.0125) -> tuple[VehicleClock, float, float]:
    """A clock fed ``n`` punctual reports; its last report (wall, boot)."""
    c = VehicleClock()
    for k in range(n):
        c.update(100.0 + rate * period * k, period * k)
    return c, period * (n - 1), 100.0 + rate * period * (n - 1)


def test_a_late_report_holds_the_clock_instead_of_stepping_it_back():
    c, w, b = _settled()
    assert c.now(w + 0.1) == pytest.approx(b + 0.4)
    # the simulator stalled: the next report, at w + 0.1, says only b + 0.05
    c.update(b + 0.05, w + 0.1)
    assert c.now(w + 0.1) == pytest.approx(b + 0.4)  # not b + 0.05
    rate = c.rate  # the stall lowered the estimate a little
    slow = rate * (1 - SLEW_FRACTION)
    assert c.now(w + 0.15) == pytest.approx(b + 0.4 + 0.05 * slow)  # held (SLEW_FRACTION 1: no slower run)
    # the extrapolation from the new report catches up, then the clock runs with it
    catch = w + 0.1 + 0.35 / (rate - slow)
    assert c.now(catch + 0.02) == pytest.approx(b + 0.05 + rate * (catch + 0.02 - w - 0.1))


def test_a_report_ahead_of_the_clock_moves_it_forward_at_once():
    c, w, b = _settled()
    c.update(b + 0.3, w + 0.01)  # the sim ran faster than measured
    assert c.now(w + 0.01) == pytest.approx(b + 0.3)


def test_the_extrapolation_stops_ahead_of_the_last_report():
    c, w, b = _settled()
    assert not c.stale(w + 0.2) and c.now(w + 0.2) == pytest.approx(b + 0.8)
    assert c.now(w + 0.5) == pytest.approx(b + MAX_AHEAD_S) and c.stale(w + 0.5)
    assert c.now(w + 10.0) == pytest.approx(b + MAX_AHEAD_S)
    c.update(b + 2.0, w + 0.5)  # reports again (the simulator ran on): forward at once
    assert c.now(w + 0.5) == pytest.approx(b + 2.0) and not c.stale(w + 0.5)


def test_a_restart_still_resets_the_clock_and_is_counted():
    c, w, b = _settled()
    c.update(b - 0.5, w + 0.05)  # back by less than 1 s: late, not a restart
    assert c.restarts == 0 and c.now(w + 0.05) >= b + 0.2
    c.update(1.5, w + 0.1)  # back by more than 1 s: a restarted simulator
    assert c.restarts == 1 and not c.settled
    assert c.now(w + 0.1) == pytest.approx(1.5)  # steps back to the new clock at once


def test_lockstep_pinned_time_is_exact():
    c, w, _ = _settled()
    c.update(110.0, w + 1.0)  # a report that would slew the free-running clock
    for t in (0.0, 20.0, 20.25, 5.0):  # the pacer sets it; the clock reads exactly that
        c.pinned = t
        assert c.now(w + 3.0) == t and c.own_now(w + 3.0) == t and c.to_fleet(19.9) == 19.9


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 0.05), st.floats(-0.9, 0.3), st.booleans()), min_size=2, max_size=80))
def test_reports_late_or_early_never_make_the_clock_go_back(steps):
    """Any report sequence within 1 s of the last (no restart): now() is non-decreasing in wall time."""
    c = VehicleClock()
    wall, top, last = 0.0, 50.0, -np.inf
    for dw, db, query in steps:
        wall += dw
        if query:
            for f in (c.now, c.own_now):
                assert f(wall) >= f(wall - dw)  # also between the queries
        else:
            boot = top + RATE * dw + db  # never more than 0.9 s behind the latest report
            top = max(top, boot)
            c.update(boot, wall)
        if c.running:
            t = c.now(wall)
            assert t >= last
            last = t
    assert c.restarts == 0


def _simulated(seed: int, clock: VehicleClock, n: int = 8000) -> tuple[np.ndarray, np.ndarray]:
    """The clock read every 25 ms of wall time against a simulator at rate 4 (readings, truth).

    Reports every 12.5 ms of wall time (0.05 s of sim time, ArduPlane's ATTITUDE) stamped with
    the simulator's time, arriving with loopback jitter (exponential, 3 ms mean); the ground
    station stalls now and then (30-150 ms: what arrives meanwhile is read at the end) and so
    does the simulator (50-150 ms without progress, then 1.5 times the rate until it has
    caught up: ArduPlane SITL under load).
    """
    rng = np.random.default_rng(seed)
    dt = 0.0125
    walls = np.arange(n) * dt
    adv = np.full(n, RATE * dt)
    k = 0
    while k < n:
        if rng.random() < 0.01:
            m = int(rng.integers(4, 12))
            adv[k:k + m] = 0.0
            adv[k + m:k + 3 * m] = 1.5 * RATE * dt
            k += 3 * m
        else:
            k += 1
    truth = 100.0 + np.concatenate([[0.0], np.cumsum(adv)[:-1]])
    arrive = walls + rng.exponential(0.003, n)
    for s0 in np.sort(rng.uniform(0.0, walls[-1], n // 200)):
        s1 = s0 + rng.uniform(0.03, 0.15)
        arrive = np.where((arrive > s0) & (arrive < s1), s1, arrive)
    q = rng.uniform(0.0, 0.025)
    got, true = [], []
    for i in np.argsort(arrive, kind="stable"):
        while q < arrive[i]:
            if clock.running:
                got.append(clock.now(q))
                true.append(np.interp(q, walls, truth))
            q += 0.025
        clock.update(round(float(truth[i]), 3), float(arrive[i]))
    return np.array(got[200:]), np.array(true[200:])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jittered_reports_never_step_the_clock_back_and_it_stays_accurate(seed):
    got, true = _simulated(seed, VehicleClock())
    assert np.all(np.diff(got) >= 0.0)
    err = got - true
    assert abs(float(np.mean(err))) < 0.02  # s of sim time
    assert float(np.percentile(np.abs(err), 95)) < 0.1
    assert float(np.max(np.abs(err))) < 0.6  # a simulator stall of up to 0.6 s


def test_the_offset_filter_never_steps_the_fleet_time_back():
    """A second autopilot 0.8 s behind, both with jittered and late reports: neither clock's fleet time goes back."""
    rng = np.random.default_rng(7)
    f = KnownFleet(ORIGIN)
    events = []
    for k in range(2000):
        wall = 0.0125 * k
        for s, b0 in ((1, 100.0), (2, 99.2)):
            late = float(rng.exponential(0.004)) + (0.1 if rng.random() < 0.01 else 0.0)
            events.append((wall + late, s, int(round((b0 + RATE * wall) * 1000))))
    last = {1: -np.inf, 2: -np.inf}
    for w, s, t_ms in sorted(events):
        f.heard(s, w)
        f.on_time(s, t_ms, w)
        for s2, tr in f.tracks.items():
            t = tr.clock.now(w)
            assert t >= last[s2], (w, s2)
            last[s2] = t
    c1, c2 = f.tracks[1].clock, f.tracks[2].clock
    assert c2.offset_s - c1.offset_s == pytest.approx(0.8, abs=0.02)  # whichever came first is the base
    assert c2.now(w) == pytest.approx(c1.now(w), abs=0.05)


def test_a_silent_reference_hands_the_fleet_time_to_the_next_vehicle():
    f = KnownFleet(ORIGIN)
    for k in range(80):
        w = 0.0125 * k
        for s in (1, 2):
            if s == 2 or k < 40:  # vehicle 1 falls silent at k = 40
                f.heard(s, w)
                f.on_time(s, int(round((100.0 + RATE * w) * 1000)), w)
    w = 0.0125 * 79 + 0.01  # vehicle 1 silent for 0.5 s of wall time (2 s of sim time): not yet lost
    assert f.tracks[1].clock.stale(w) and not f.tracks[2].clock.stale(w)
    assert f.reference_clock(None, w) is f.tracks[2].clock
    assert f.now(w) == pytest.approx(100.0 + RATE * w, abs=0.05)
    assert f.tracks[1].clock.now(w) == pytest.approx(100.0 + RATE * 0.0125 * 39 + MAX_AHEAD_S)
    assert f.reference_clock(None) is f.tracks[1].clock  # without a wall time: the lowest, as before
