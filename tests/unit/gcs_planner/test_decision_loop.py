"""The planner loop's decisions against remote commands: paused means held, whenever it arrives."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest

from gcs_planner.contract import Decision, TargetFix


class _SlowHost:
    """Stands for PlannerWorker: ``decide`` blocks until the test releases it."""

    kind = "fake"

    def __init__(self) -> None:
        self.built = True
        self.started = asyncio.Event()
        self.release = asyncio.Event()
        self.returned = asyncio.Event()
        self.calls = 0

    async def warm_up(self, *a) -> float:
        return 0.0

    async def decide(self, t_s, uavs, fixes):
        self.calls += 1
        self.started.set()
        await self.release.wait()
        n = len(uavs)
        d = Decision(t_s=t_s, sysids=tuple(u.sysid for u in uavs), roll_cmd=np.full(n, 0.6),
                     plan=np.full((n, 5), 0.6), predicted_paths=np.zeros((n, 5, 2)), target_pred=np.zeros((5, 2)),
                     target_cov=np.zeros((5, 2, 2)), target_est=np.zeros(6), target_est_cov=np.eye(6),
                     cost=1.0, nfev=1)
        self.returned.set()
        return d, 0.001

    def shutdown(self) -> None:
        pass


def _station():
    from gcs_planner.app import AppConfig, GroundStation
    from gcs_planner.link.state import LinkState

    gs = GroundStation(AppConfig(scenario="urban1", vehicles=("udp:127.0.0.1:9",), planner_executor="thread"))
    gs.host.shutdown()
    gs.host = gs.decision_loop.host = _SlowHost()
    lk = gs.links[0]
    lk.sysid, lk.state = 1, LinkState.ACTIVE
    tr = gs.fleet.track(1)
    tr.airspeed_mps, tr.roll_limit_rad, tr.tan_fov = 30.0, math.radians(45.0), 1.0
    wall = time.monotonic()
    tr.clock.update(10.0, wall - 1.0)
    tr.clock.update(11.0, wall - 0.5)  # a settled clock at sim rate 2
    tr.last_rx_wall = wall
    tr.pos_t_s = tr.att_t_s = 11.0
    gs.fleet._fixes.append(TargetFix(1, 11.0, np.array([0.0, 0.0]), None, 5.0))
    lk.roll_cmd = 0.1  # what the vehicle is flying now
    return gs, lk


async def _run_reporting(gs):
    """The decision loop, with vehicle 1 reporting its sim time (rate 2) every 10 ms meanwhile.

    A vehicle that reports nothing is silent: its clock stops 1 s of sim time after its last
    report (gcs_planner.fleet.vehicle_clock.MAX_AHEAD_S), and so would the decisions.
    """
    tr = gs.fleet.track(1)
    w1 = time.monotonic() - 0.5  # the fixture's report of 11.0 s

    async def feed():
        while True:
            w = time.monotonic()
            tr.clock.update(11.0 + 2.0 * (w - w1), w)
            tr.last_rx_wall = w
            await asyncio.sleep(0.01)

    feeder = asyncio.ensure_future(feed())
    try:
        await gs.decision_loop.run()
    finally:
        feeder.cancel()


async def test_a_pause_that_arrives_during_a_decision_is_held():
    gs, lk = _station()
    task = asyncio.create_task(_run_reporting(gs))
    try:
        await asyncio.wait_for(gs.host.started.wait(), 10)
        rep = gs.handle_command({"cmd": "pause"})  # while the decision is being computed
        assert rep == {"paused": True}
        gs.host.release.set()
        await asyncio.wait_for(gs.host.returned.wait(), 10)
        for _ in range(20):  # let the loop go on after the decision came back
            await asyncio.sleep(0.01)
        assert lk.follower.plan is None and lk.current_roll() == pytest.approx(0.1)  # held, not the plan's 0.6
        assert gs.decision_loop.discarded_while_paused == 1 and gs.decisions == []
        gs.handle_command({"cmd": "resume"})
        gs.host.started.clear()
        await asyncio.wait_for(gs.host.started.wait(), 10)  # planning goes on after resume
        for _ in range(50):
            if lk.follower.plan is not None:
                break
            await asyncio.sleep(0.01)
        assert lk.follower.plan is not None and lk.follower.plan[2][0] == pytest.approx(0.6)
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task


async def test_the_run_ends_duration_after_the_first_decision():
    gs, lk = _station()
    gs.host.release.set()
    task = asyncio.create_task(_run_reporting(gs))
    try:
        await asyncio.wait_for(gs.host.returned.wait(), 10)
        assert gs.end_t == pytest.approx(gs.decision_loop.first_decision_t + gs.duration_s)
        assert gs.decision_loop.first_decision_t >= 11.0  # the sim time of the decision, not 0 (the boot)
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task


class _AimingHost(_SlowHost):
    """A host whose decisions aim the gimbals at a point (as a pointable planner's do)."""

    async def decide(self, t_s, uavs, fixes):
        d, s = await super().decide(t_s, uavs, fixes)
        import dataclasses

        return dataclasses.replace(d, gimbal_roi=np.tile([120.0, -40.0, 0.5], (len(d.sysids), 1))), s


@pytest.mark.parametrize("aiming", [False, True])
async def test_a_decision_sends_its_regions_of_interest_and_a_nadir_one_none(aiming):
    from protocol.gimbal import parse_roi_location

    gs, lk = _station()
    gs.host = gs.decision_loop.host = _AimingHost() if aiming else _SlowHost()
    sent: list = []
    lk.send = sent.append  # type: ignore[method-assign]
    gs.host.release.set()
    task = asyncio.create_task(_run_reporting(gs))
    try:
        await asyncio.wait_for(gs.host.returned.wait(), 10)
        for _ in range(20):
            await asyncio.sleep(0.01)
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
    rois = [m for m in sent if m.get_type() == "COMMAND_INT"]
    if not aiming:
        assert rois == [] and lk.gimbal.roi_sent == 0
        return
    assert len(rois) >= 1 and lk.gimbal.roi_sent == len(rois)
    loc = parse_roi_location(rois[0])
    e, n, _ = gs.origin.geodetic_to_enu(loc.lat_deg, loc.lon_deg, gs.origin.alt_m)
    assert math.hypot(float(e) - 120.0, float(n) + 40.0) < 0.05


class _CueHost(_SlowHost):
    """Records the cues handed to the planner: (x, y, r, the cue's sim time)."""

    def __init__(self) -> None:
        super().__init__()
        self.cues: list[tuple[float, float, float, float]] = []

    async def cue(self, x_m, y_m, radius_m, t_s):
        self.cues.append((x_m, y_m, radius_m, t_s))
        return "kept"


async def test_a_cue_given_before_the_first_decision_is_dated_back_by_its_age_in_sim_time():
    from gcs_planner.cue import Cue

    gs, lk = _station()
    gs.host = gs.decision_loop.host = _CueHost()
    gs.host.release.set()
    given = time.monotonic() - 1.5  # given 1.5 s of wall time ago: 3 s of sim time at rate 2
    gs.decision_loop.cue(Cue(400.0, 500.0, 150.0, "--cue", received_mono=given))
    task = asyncio.create_task(_run_reporting(gs))
    try:
        await asyncio.wait_for(gs.host.returned.wait(), 10)
        waited = time.monotonic() - given  # the cue was applied before this (no race with the load)
        (x, y, r, t_cue), = gs.host.cues
        t_plan = gs.decision_loop.first_decision_t
        assert (x, y, r) == (400.0, 500.0, 150.0)
        assert 3.0 <= t_plan - t_cue <= 2.0 * waited * 1.01  # its age at the vehicle's rate 2 (1 % for the rate estimate)
        assert gs.decision_loop.cue_rows[0]["age_s"] == pytest.approx(t_plan - t_cue, abs=1e-3)
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
