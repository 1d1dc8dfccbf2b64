"""Online identification where the planner runs: tracker, closed loop, summary, Rerun, MQTT."""

from __future__ import annotations

import json
import math
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.contract import Decision, UavObs
from gcs_planner.fleet.roll_tracker import RollTrackConfig, RollTracker
from protocol.mqtt_topics import decision_payload, encode


def _obs(sysid: int, east: float = 0.0, north: float = 0.0, tan_fov: float = 1.0) -> UavObs:
    return UavObs(sysid, east, north, 200.0, 0.0, 0.0, 30.0, math.radians(45), tan_fov)


def _decision(t: float, sysids: tuple[int, ...], first: list[tuple[float, float]]) -> Decision:
    L = 3
    paths = np.array([[p] * L for p in first], dtype=float)
    return Decision(t_s=t, sysids=sysids, roll_cmd=np.zeros(len(sysids)), plan=np.zeros((len(sysids), L)),
                    predicted_paths=paths, target_pred=np.zeros((L, 2)), target_cov=np.tile(np.eye(2), (L, 1, 1)),
                    target_est=np.zeros(6), target_est_cov=np.eye(6), cost=0.0, nfev=1)


def _fly(tracker: RollTracker, sysid: int, lag_s: float, seconds: float, rng: np.random.Generator) -> None:
    """A vehicle whose roll follows 1 Hz commands through a first-order lag, reported at 10 Hz."""
    dt, phi, yaw = 0.01, 0.0, 0.0
    cmd = 0.0
    for k in range(int(seconds / dt)):
        t = k * dt
        if k % 100 == 0:
            cmd = float(rng.uniform(-0.6, 0.6))
            tracker.add_command(sysid, t, cmd)
        phi += (cmd - phi) * (1.0 - math.exp(-dt / lag_s))
        yaw = (yaw + 0.8 * 9.80665 * math.tan(phi) / 30.0 * dt + math.pi) % (2 * math.pi) - math.pi
        if k % 10 == 0:
            tracker.add_attitude(sysid, t, phi, yaw, 30.0)


def test_advertised_model_until_the_fit_is_trustworthy_then_the_fit():
    tr = RollTracker(RollTrackConfig(refit_every_s=1.0))
    tr.vehicle(1, advertised_tau_s=0.25)
    _fly(tr, 1, 0.9, 6.0, np.random.default_rng(0))
    assert tr.apply(6.0, [_obs(1)])[0].roll_lag_s == 0.25  # too few samples yet: RLL2SRV_TCONST
    _fly(tr, 1, 0.9, 30.0, np.random.default_rng(1))
    u = tr.apply(30.0, [_obs(1)])[0]
    assert u.roll_lag_s == pytest.approx(0.9, abs=0.1)
    assert u.turn_gain == pytest.approx(0.8, abs=0.05)
    assert tr.summary()["1"]["source"] == "fit"


def test_margin_is_the_percentile_of_the_one_decision_errors_and_obstacles_are_untouched():
    tr = RollTracker(RollTrackConfig(margin_percentile=90.0, min_margin_samples=5), sample_time_s=1.0)
    tr.vehicle(1)
    errors = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]
    t = 0.0
    tr.apply(t, [_obs(1)])
    for e in errors:
        tr.on_decision(_decision(t, (1,), [(100.0 + e, 0.0)]))
        t += 1.0
        u = tr.apply(t, [_obs(1, east=100.0), _obs(77, tan_fov=1e-9)])
    assert u[0].sep_margin_m == pytest.approx(float(np.percentile(errors, 90)))
    assert u[1] == _obs(77, tan_fov=1e-9)
    # a prediction for another instant (a skipped decision) is not measured
    tr.on_decision(_decision(t, (1,), [(0.0, 0.0)]))
    tr.apply(t + 3.0, [_obs(1, east=100.0)])
    assert tr.summary()["1"]["prediction_errors"] == len(errors)


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="margin_percentile"):
        RollTrackConfig(margin_percentile=120.0)
    with pytest.raises(ValueError, match="margin_window"):
        RollTrackConfig(margin_window=0)


def test_closed_loop_identification_recovers_the_hidden_lag_and_fills_the_metrics():
    """The in-process loop sees commands and attitude only; its fit finds the hidden 1 s lag
    plus the advertised 0.25 s roll loop (a first-order equivalent of about 1.25 s)."""
    from sim_vehicle.scenario import load_scenario
    from tools.closed_loop.loop import run_closed_loop
    from tools.closed_loop.planner_config import build_config
    from tools.closed_loop.planner_factory import DEFAULT_PLANNER_FACTORY, load_factory

    sc = load_scenario("urban1")
    cfg = build_config(DEFAULT_PLANNER_FACTORY, "lgvf", sc.map, ())
    planner = load_factory(DEFAULT_PLANNER_FACTORY)("lgvf", sc.map, np.random.default_rng(0), cfg)
    with tempfile.TemporaryDirectory() as tmp:
        metrics, _, _ = run_closed_loop(sc, planner, 0, Path(tmp) / "t.csv", duration_s=40.0, roll_lag_s=1.0,
                                        identify=True)
    models = json.loads(metrics["roll_model"])
    assert set(models) == {"1", "2", "3"}
    fitted = [m for m in models.values() if m["source"] == "fit"]
    assert fitted, models
    for m in fitted:
        assert m["lag_s"] == pytest.approx(1.25, abs=0.2)
        assert m["turn_gain"] == pytest.approx(1.0, abs=0.05)
    assert metrics["id_sep_margin_m"] >= 0.0 and math.isfinite(metrics["id_lag_s"])


def test_mqtt_plan_carries_the_roll_model():
    d = _decision(1.0, (1,), [(0.0, 0.0)])
    assert "roll_model" not in decision_payload(d)
    d.info["roll_model"] = {"1": {"lag_s": 1.2, "turn_gain": 0.74, "sep_margin_m": 3.5}}
    out = json.loads(encode(decision_payload(d)))
    assert out["roll_model"]["1"]["lag_s"] == 1.2 and out["roll_model"]["1"]["turn_gain"] == 0.74


def test_summary_prints_and_keeps_the_roll_model():
    from gcs_planner.summary import build_summary, format_summary

    tr = RollTracker(RollTrackConfig(refit_every_s=1.0))
    tr.vehicle(1, advertised_tau_s=0.25)
    _fly(tr, 1, 0.5, 30.0, np.random.default_rng(2))
    tr.apply(30.0, [_obs(1)])
    vehicles = [{"sysid": 1, "roll_model": tr.vehicles[1].as_dict()}, {"sysid": 2, "roll_model": None}]
    s = build_summary(method="cro", scenario="x", seed=0, duration_s=10.0, sim_time_s=10.0, wall_time_s=1.0,
                      decision_s=[], target_detected_s=0.0, detections=0, min_separation_m=math.inf,
                      min_separation_at=None, vehicles=vehicles, events=[], setpoints_sent=0,  # type: ignore[arg-type]
                      rejected_frames=0, frames_rx=0, frames_tx=0, skipped_decisions=0)
    text = format_summary(s)
    assert re.search(r"roll model of uav1 \(fit\): lag 0\.[45]\d s \(delay .* s \+ tau .* s, rms .* deg\), "
                     r"turn gain 0\.[78]\d, separation margin 0\.0 m", text), text
    assert s.vehicles[0]["roll_model"]["source"] == "fit"  # type: ignore[index]


def test_rerun_logs_the_roll_model_under_the_vehicle(tmp_path):
    from rerun.chunk import RrdReader

    from gcs_planner.adapters.rerun_log import RerunLogger

    d = _decision(1.0, (1,), [(0.0, 0.0)])
    d.info["roll_model"] = {"1": {"lag_s": 1.2, "delay_s": 0.1, "tau_s": 1.1, "turn_gain": 0.74,
                                  "rms_deg": 0.5, "sep_margin_m": 3.5, "source": "fit"}}
    out = tmp_path / "r.rrd"
    log = RerunLogger.from_specs([f"save={out}"], "test-roll-model", app="planner")
    log.log_decision(d, [_obs(1)])
    log.close()
    paths = set(RrdReader(str(out)).store().schema().entity_paths())
    for key in ("lag_s", "delay_s", "tau_s", "turn_gain", "rms_deg", "sep_margin_m"):
        assert f"/world/uav/1/roll_model/{key}" in paths
