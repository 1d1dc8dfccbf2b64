"""The human summary says what happened: no vehicle answered, the start-up, no 'nan' or 'uavNone'."""

from __future__ import annotations

from gcs_planner.summary import build_summary, format_summary


def _vehicle(url: str, sysid: int | None, rx: int, tx: int) -> dict:
    return {"url": url, "sysid": sysid, "frames_rx": rx, "frames_tx": tx, "max_setpoint_gap_sim_ms": 0.0,
            "link_quality": {"loss": 0.0, "loss_recent": 0.0, "lost": 0, "duplicates": 0, "late": 0},
            "wind": None, "camera": None, "bringup_error": None,
            "roll_model": {"source": "advertised", "lag_s": 0.25, "turn_gain": 1.0, "sep_margin_m": 10.0}}


def _summary(vehicles, **kw):
    base = dict(method="cro", scenario="urban1", seed=0, duration_s=100.0, sim_time_s=None, wall_time_s=3.2,
                decision_s=[], target_detected_s=0.0, detections=0, min_separation_m=float("inf"),
                min_separation_at=None, vehicles=vehicles, events=[], setpoints_sent=0, rejected_frames=0,
                frames_rx=0, frames_tx=90, skipped_decisions=0, exit_reason="no vehicle heard for 3 s")
    base.update(kw)
    return build_summary(**base)


def test_no_simulator_says_no_vehicle_answered() -> None:
    urls = [f"udp:127.0.0.1:{14560 + 10 * i}" for i in range(3)]
    text = format_summary(_summary([_vehicle(u, None, 0, 30) for u in urls]))
    assert "nan" not in text and "uavNone" not in text and "loss 0.0 %" not in text
    assert "3 vehicle(s), no vehicle answered in 3.2 s wall (no vehicle heard for 3 s)" in text
    for u in urls:
        assert f"link of {u}: nothing received (30 frame(s) sent): no vehicle answered there" in text


def test_a_run_prints_its_start_up_and_its_links() -> None:
    s = _summary([_vehicle("udp:127.0.0.1:14560", 1, 500, 300)], sim_time_s=40.0, decision_s=[0.05, 0.04],
                 first_decision_t_s=30.5, startup_wall_s=1.42, first_decision_ms=50.0, exit_reason="duration reached")
    text = format_summary(s)
    assert "start-up: first decision 1.42 s after the process started (for t=30.5 s sim; it took 50.0 ms)" in text
    assert "link of uav1: loss 0.0 %" in text and "roll model of uav1" in text
    assert s.startup_wall_s == 1.42 and s.first_decision_t_s == 30.5
