"""The ground station in lockstep against an in-process simulator that answers as the protocol says.

The fake simulator (tests/helpers/fake_lockstep.py) advances only when released and answers
synchronously, so these tests wait on the run's end, never on a timer.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from gcs_planner.contract import Decision
from tests.helpers.determinism import assert_same_runs_async
from tests.helpers.fake_lockstep import PHYSICS_HZ, FakeLockstepSim


class _Host:
    """Stands for PlannerWorker: a decision that depends only on its inputs (records them)."""

    kind = "fake"

    def __init__(self) -> None:
        self.built = False
        self.guards: list[float | None] = []
        self.calls: list[tuple[float, tuple[int, ...], list[float]]] = []

    async def warm_up(self, *a) -> float:
        return 0.0

    async def build(self, method, scenario, seed, max_evals, guard_s, overrides=()) -> str:
        self.built = True
        self.guards.append(guard_s)
        return "fake"

    async def decide(self, t_s, uavs, fixes):
        self.calls.append((t_s, tuple(u.sysid for u in uavs if u.sysid < 100), [f.t_s for f in fixes]))
        n = len(uavs)
        roll = 0.2 * math.sin(t_s + sum(u.east for u in uavs) / 1000.0)
        d = Decision(t_s=t_s, sysids=tuple(u.sysid for u in uavs), roll_cmd=np.full(n, roll),
                     plan=np.full((n, 5), roll), predicted_paths=np.zeros((n, 5, 2)), target_pred=np.zeros((5, 2)),
                     target_cov=np.zeros((5, 2, 2)), target_est=np.zeros(6), target_est_cov=np.eye(6),
                     cost=float(t_s), nfev=7)
        return d, 0.001

    async def set_weights(self, w):
        return w

    def shutdown(self) -> None:
        pass


def _station(n: int = 2, duration_s: float = 5.0, answer: str = "lockstep", lockstep: bool = True,
             idle_exit_s: float = 10.0, fixes: bool = True, ack_timeout_s: float = 10.0):
    from gcs_planner.app import AppConfig, GroundStation
    from gcs_planner.link.config import LinkConfig

    urls = tuple(f"udp:127.0.0.1:{9 + i}" for i in range(n))
    cfg = AppConfig(scenario="urban1", vehicles=urls, planner_executor="thread", duration_s=duration_s,
                    lockstep=lockstep, idle_exit_s=idle_exit_s, timeout_s=120.0, ack_timeout_s=ack_timeout_s,
                    link=LinkConfig(handshake_timeout_s=1.0, request_timeout_s=0.2))
    gs = GroundStation(cfg)
    gs.host.shutdown()
    gs.host = gs.decision_loop.host = _Host()
    sim = FakeLockstepSim(gs.links, gs.origin, answer=answer, fixes=fixes)
    return gs, sim


async def _run(gs):
    return await asyncio.wait_for(gs.run(), 120)


async def test_lockstep_decides_on_the_sample_grid_after_the_acks_and_streams_setpoints_at_10_hz():
    gs, sim = _station(duration_s=5.0)
    summary = await _run(gs)
    assert gs.error is None and summary.exit_reason == "duration reached"
    # no fix at t = 0 (the first at 0.5 s): one span loitering, then decisions every Ts from t = 1
    rows = summary.extra["decision_log"]
    assert [r["t_s"] for r in rows] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert gs.host.guards == [None]  # evaluations only, no wall-clock guard
    # every row is free of wall-clock values; the timings are kept apart
    assert all(set(r) == {"t_s", "nfev", "cost", "n_fixes", "sysids", "roll_cmd_deg", "stop"} for r in rows)
    assert [w["t_s"] for w in summary.extra["decision_wall_log"]] == [1.0, 2.0, 3.0, 4.0, 5.0]
    # each decision had everything up to its instant: the fixes up to t_k, sorted
    for t, sysids, fix_t in gs.host.calls:
        assert sysids == (1, 2) and fix_t == sorted(fix_t) and all(ft <= t for ft in fix_t)
    assert gs.host.calls[0][2] == [0.5, 0.5, 1.0, 1.0]
    assert summary.extra["first_decision_t_s"] == 1.0 and summary.extra["end_t_s"] == 6.0
    assert sim.ticks == 6 * PHYSICS_HZ  # released up to the end, never beyond
    for v in sim.vehicles:
        # after the bring-up (at t = 0, the clock held), nothing but a setpoint, a heartbeat and
        # the release reaches a vehicle, and only at the hold points: every 0.1 s of sim time
        sub = PHYSICS_HZ // 10
        spans: dict[int, list[str]] = {}
        for ticks, mtype in v.received:
            if ticks > 0:
                spans.setdefault(ticks, []).append(mtype)
        for ticks, kinds in spans.items():
            assert ticks % sub == 0, (ticks, kinds)
            assert kinds in (["SET_ATTITUDE_TARGET", "HEARTBEAT", "COMMAND_LONG"],
                             ["HEARTBEAT", "COMMAND_LONG"]), (ticks, kinds)
        # setpoints at 10 Hz from the first decision on, each the plan's roll of its instant
        # (the plan holds one roll per sample time: the decision's first roll for the span)
        assert [tk for tk, _ in v.setpoints] == list(range(PHYSICS_HZ, 6 * PHYSICS_HZ, sub))
        rolls = [r["roll_cmd_deg"][r["sysids"].index(v.sysid)] for r in rows]
        got = [math.degrees(r) for _, r in v.setpoints]
        assert np.allclose(got, np.repeat(rolls, 10), atol=0.01)
    assert all(q["link_quality"]["lost"] == 0 and q["lockstep"] == "accepted" for q in summary.vehicles)


async def test_two_lockstep_runs_make_the_same_decisions():
    ra, _ = await assert_same_runs_async(lambda: _run(_station(duration_s=4.0)[0]),
                                         key=lambda summary: summary.extra["decision_log"])
    assert len(ra.extra["decision_log"]) == 4


async def test_a_fix_before_t0_gives_the_first_decision_at_t0():
    gs, sim = _station(duration_s=2.0)
    sim.early_fix = True
    summary = await _run(gs)
    assert [r["t_s"] for r in summary.extra["decision_log"]] == [0.0, 1.0]
    assert gs.host.calls[0][2] == [0.0, 0.0]


async def test_a_link_that_does_not_acknowledge_is_skipped_for_the_step_and_counted():
    gs, sim = _station(duration_s=2.0, ack_timeout_s=0.3)
    sim.drop_acks.add(2)
    summary = await _run(gs)
    assert summary.exit_reason == "duration reached"
    assert summary.extra["ack_timeouts"] >= 3 and gs.links[1].lockstep.ack_timeouts == summary.extra["ack_timeouts"]
    assert gs.links[0].lockstep.ack_timeouts == 0
    # its telemetry still arrives (only the ACK is missing): it is not lost and stays planned
    assert summary.vehicles_lost == [] and all(r["sysids"] == [1, 2] for r in summary.extra["decision_log"])


async def test_a_held_clock_never_looks_like_silence_and_a_silent_vehicle_is_lost_in_sim_time():
    gs, sim = _station(duration_s=8.0, ack_timeout_s=0.3)
    orig = sim._step

    def step():
        orig()
        if sim.t_s >= 3.0:
            sim.silenced.add(2)  # from t = 3 s vehicle 2 sends nothing (an outage)
    sim._step = step
    summary = await _run(gs)
    lost = [e for e in summary.events if e["kind"] == "lost"]
    assert [e["sysid"] for e in lost] == [2]
    # its last report at t = 3.0 s: lost at the first acknowledged horizon (sub-steps of 0.1 s)
    # more than 2.5 s later
    assert lost[0]["t_s"] == pytest.approx(5.6)
    # waited for (and skipped) at every sub-step until then, not after: the first miss with the
    # full --ack-timeout, the next ones only a short grace after the others answered
    missed = gs.links[1].lockstep.ack_timeouts
    assert 20 <= missed <= 30 and gs.links[0].lockstep.ack_timeouts == 0
    assert gs.host.calls[-1][1] == (1,)  # planned without it (it is an obstacle now)


async def test_handshake_denied_ends_the_run_with_the_lockstep_hint():
    gs, _ = _station(answer="denied")
    await _run(gs)
    assert gs.error == ("vehicle 1 at udp:127.0.0.1:9 is not in lockstep (start sim-vehicle with --lockstep, "
                        "or run gcs-planner without --lockstep)")
    assert gs.decisions == []


async def test_handshake_unsupported_or_unanswered_says_the_vehicle_does_not_speak_lockstep():
    for answer, why in (("unsupported", "unsupported"), ("silent", "no answer")):
        gs, _ = _station(answer=answer, n=1)
        await _run(gs)
        assert gs.error == ("vehicle 1 at udp:127.0.0.1:9 does not speak cotrack's lockstep release "
                            f"(MAV_CMD_USER_1): {why}")


async def test_a_ground_station_without_lockstep_facing_a_held_simulator_stops_with_the_hint():
    gs, _ = _station(answer="held", lockstep=False, idle_exit_s=1.0, n=1)
    summary = await _run(gs)
    assert gs.error == "the simulator is in lockstep: run gcs-planner with --lockstep"
    assert summary.exit_reason == "simulator held in lockstep" and gs.links[0].lockstep.held_notices >= 1


def test_cli_lockstep_flag_and_exit_status_on_a_refused_handshake(monkeypatch, capsys):
    import gcs_planner.__main__ as cli

    args = cli.build_parser().parse_args(["--scenario", "urban1", "--lockstep", "--ack-timeout", "3"])
    cfg = cli.config_from_args(args)
    assert cfg.lockstep and cfg.ack_timeout_s == 3.0
    assert not cli.config_from_args(cli.build_parser().parse_args(["--scenario", "urban1"])).lockstep

    class _GS:
        summary = None
        never_heard = False
        error = "vehicle 1 at udp:127.0.0.1:14560 is not in lockstep (...)"

        def __init__(self, *a, **kw):
            self.startup_marks = {}
            self.decision_loop = type("Loop", (), {"on_warm": None})()

        async def run(self):
            return None

    class _Host:
        kind = "fake"

        def __init__(self, *a):
            pass

        def preload(self):
            pass

        def start_warm_up(self, *a):
            pass

        def shutdown(self):
            pass

    monkeypatch.setattr("gcs_planner.app.GroundStation", _GS)
    monkeypatch.setattr("gcs_planner.planner_worker.PlannerWorker", _Host)
    monkeypatch.setattr("gcs_planner.adapters.observers.attach_observers", lambda gs: [])
    assert cli.main(["--scenario", "urban1", "--lockstep"]) == 2
    assert "gcs-planner: error: vehicle 1 at udp:127.0.0.1:14560 is not in lockstep" in capsys.readouterr().err


async def test_the_link_loss_estimate_reaches_mqtt_vehicle_state_and_rerun_metrics():
    from gcs_planner.adapters.observers import MqttObserver, RerunObserver

    gs, sim = _station(duration_s=2.0)
    orig = sim._tx
    count = {"n": 0}

    def lossy_tx(v, msg):  # every 5th frame of vehicle 2 lost on the way
        if v.sysid == 2:
            count["n"] += 1
            if count["n"] % 5 == 0 and msg.get_type() in ("GLOBAL_POSITION_INT", "ATTITUDE"):
                v.codec.encode(msg)  # it was sent (its sequence number is used), never arrives
                return
        orig(v, msg)
    sim._tx = lossy_tx
    await _run(gs)
    loss2 = gs.links[1].quality.loss
    assert loss2 > 0.05 and gs.links[0].quality.loss == 0.0

    class _Bridge:
        def __init__(self):
            self.states = {}
            self.got = asyncio.Event()

        def publish_state(self, t, uav, **extra):
            self.states[uav.sysid] = extra
            if len(self.states) == 2:
                self.got.set()

    mq = MqttObserver(gs, "mqtt://127.0.0.1:1", "t1")
    mq.bridge = _Bridge()
    task = asyncio.create_task(mq.run())
    try:
        await asyncio.wait_for(mq.bridge.got.wait(), 30)
    finally:
        task.cancel()
    assert mq.bridge.states[2]["link_quality"]["loss"] == round(loss2, 4)
    assert mq.bridge.states[1]["link_quality"]["lost"] == 0

    class _Rerun:
        def __init__(self):
            self.metrics = {}

        def log_scenario(self, sc):
            pass

        def log_decision(self, d, uavs):
            pass

        def log_metrics(self, t, **kw):
            self.metrics.update(kw)

        def log_event(self, t, text, level="INFO"):
            pass

    rr = RerunObserver(gs, _Rerun())
    rr.on_decision(gs.decisions[-1], [], [])
    assert rr.rr.metrics["link/2/loss"] == loss2 and rr.rr.metrics["link/1/loss"] == 0.0


async def test_a_ground_station_restarted_against_a_held_world_starts_where_it_stands():
    gs, sim = _station(duration_s=2.0)
    for _ in range(int(3.5 * PHYSICS_HZ)):  # the world was run to t = 3.5 s by a previous ground station
        sim._step()
    for v in sim.vehicles:
        v.released = sim.ticks
    summary = await _run(gs)
    assert [r["t_s"] for r in summary.extra["decision_log"]] == [4.0, 5.0]
