"""tools.loss_analysis: unseen samples sorted into searching / occluded / out of reach."""

from __future__ import annotations

import csv
import math

import pytest

from tests.helpers.paths import REPO
from tools.reports.loss_analysis import classify_run, worst_runs


def _write(path, header, rows):
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def test_classify_run(tmp_path):
    truth = tmp_path / "t.csv"
    dec = tmp_path / "d.csv"
    # t, target, visible, uav1 position: t=1 searching, t=2 seen, t=3 occluded (in cone),
    # t=4 and 5 out of reach (600 m away)
    _write(truth, ["t", "target_x", "target_y", "visible", "uav1_x", "uav1_y"], [
        [1, 0, 0, 0, 50, 0], [2, 0, 0, 1, 10, 0], [3, 0, 0, 0, 100, 0], [4, 0, 0, 0, 600, 0], [5, 0, 0, 0, 600, 0]])
    _write(dec, ["t", "est_err_m", "no_target_estimate"], [
        [0, "nan", 1.0], [1, 3.0, ""], [2, 4.0, ""], [3, 5.0, ""], [4, 7.0, ""]])
    loss = classify_run(truth, dec, reach_m=200.0)
    assert (loss.searching, loss.occluded, loss.out_of_reach) == (1, 1, 2)
    assert loss.unseen == 4 and loss.visible_s == 1.0 and loss.longest_gap == 3
    assert loss.median_est_err_m == 5.0


def test_worst_runs_picks_the_lowest_then_the_first_seed(tmp_path):
    s = tmp_path / "summary.csv"
    _write(s, ["scenario", "method", "seed", "visible_s"], [
        ["a", "cro", 0, 95], ["a", "cro", 1, 90], ["a", "cro", 2, 90], ["a", "lgvf", 0, 50], ["b", "cro", 0, 99]])
    assert worst_runs(s, None) == [("a", "cro", 1, 90.0), ("a", "lgvf", 0, 50.0), ("b", "cro", 0, 99.0)]
    assert worst_runs(s, {"lgvf"}) == [("a", "lgvf", 0, 50.0)]


# --- loss episodes (tools.reports.loss_episodes) and the --episodes report ---------------------------------

_TRUTH = ["t", "target_x", "target_y", "target_vx", "target_vy", "visible", "uav1_x", "uav1_y"]
_DEC = ["t", "est_err_m", "no_target_estimate", "search", "search_mode"]


def _run(tmp_path, name="r"):
    """12 samples, reach 200 m: a prior search (t=1-2), seen (3-4), a loss right after a 90 deg turn
    (t=5 out of reach by 35 m, 6 occluded, 7 out of reach), seen (8), a lost-target search with the
    target stopped, open at the end (9-12)."""
    truth, dec = tmp_path / f"{name}.csv", tmp_path / f"{name}_decisions.csv"
    uav = {1: 50, 2: 50, 3: 10, 4: 10, 5: 235, 6: 100, 7: 600, 8: 10, 9: 600, 10: 600, 11: 600, 12: 600}
    vel = {t: (5, 0) if t <= 4 else (0, 5) if t <= 8 else (0, 0) for t in uav}
    seen = {3, 4, 8}
    _write(truth, _TRUTH, [[t, 0, 0, *vel[t], int(t in seen), uav[t], 0] for t in uav])
    rows = [[0, "nan", 1.0, 1.0, "prior"], [1, "nan", 1.0, 1.0, "prior"]]
    rows += [[t, {4: 4.0, 6: 30.0}.get(t, 2.0), "", "", ""] for t in range(2, 8)]
    rows += [[t, 50.0 + t, "", 1.0, "lost"] for t in range(8, 12)]
    _write(dec, _DEC, rows)
    return truth, dec


def test_episodes_boundaries_causes_modes_and_turns(tmp_path):
    from tools.reports.loss_episodes import episodes

    truth, dec = _run(tmp_path)
    e1, e2, e3 = episodes(truth, dec, reach_m=200.0)
    assert (e1.start_t, e1.last_t, e1.end_t, e1.length_s, e1.reacquire_s) == (1.0, 2.0, 3.0, 2.0, 2.0)
    assert (e1.searching, e1.occluded, e1.out_of_reach, e1.mode, e1.from_start) == (2, 0, 0, "search prior", True)
    assert e1.turn == "straight" and e1.heading_change_deg == 0.0
    assert (e2.start_t, e2.last_t, e2.end_t, e2.length_s, e2.reacquire_s) == (5.0, 7.0, 8.0, 3.0, 3.0)
    assert (e2.searching, e2.occluded, e2.out_of_reach, e2.mode, e2.from_start) == (0, 1, 2, "track", False)
    assert (e2.err_start_m, e2.err_end_m) == (4.0, 30.0)
    assert abs(e2.miss_m - 35.0) < 1e-9
    assert e2.turn == "turned" and abs(e2.heading_change_deg - 90.0) < 1e-9
    assert (e3.start_t, e3.last_t, e3.end_t, e3.reacquire_s, e3.open) == (9.0, 12.0, None, None, True)
    assert (e3.length_s, e3.out_of_reach, e3.mode, e3.turn) == (4.0, 4, "search lost", "stopped")
    assert (e3.err_start_m, e3.err_end_m) == (58.0, 61.0)


def test_episodes_tolerate_a_log_without_search_columns_and_no_log(tmp_path):
    from tools.reports.loss_episodes import episodes

    truth, _ = _run(tmp_path)
    dec = tmp_path / "lgvf_decisions.csv"  # LGVF: no search / search_mode columns, empty est_err_m
    _write(dec, ["t", "est_err_m", "no_target_estimate"], [[0, "", 1.0], [1, "", 1.0]] +
           [[t, "", ""] for t in range(2, 12)])
    eps = episodes(truth, dec, reach_m=200.0)
    assert [e.mode for e in eps] == ["search prior", "track", "track"]
    assert eps[0].searching == 2 and all(e.err_start_m != e.err_start_m for e in eps)  # nan: no error logged
    bare = episodes(truth, None, reach_m=200.0)
    assert [e.mode for e in bare] == ["unknown"] * 3
    assert (bare[0].searching, bare[0].occluded, bare[0].out_of_reach) == (0, 2, 0)  # no log: geometry only


def test_turn_window_and_threshold(tmp_path):
    from tools.reports.loss_episodes import episodes

    truth = tmp_path / "turn.csv"
    # heading 0 deg until t=4, 40 deg from t=5: a 40 deg change at the start t=5 is no turn (< 45)
    rows = []
    for t in range(1, 11):
        a = 0.0 if t <= 4 else math.radians(40.0)
        vx, vy = 5.0 * math.cos(a), 5.0 * math.sin(a)
        rows.append([t, 0, 0, vx, vy, int(t not in (5, 6)), 600, 0])
    _write(truth, _TRUTH, rows)
    (e,) = episodes(truth, None, reach_m=200.0)
    assert e.turn == "straight" and abs(e.heading_change_deg - 40.0) < 1e-6
    rows = [r[:3] + ([5.0, 0.0] if r[0] <= 4 else [-5.0 * 0.6, 5.0 * 0.8]) + r[5:] for r in rows]
    _write(truth, _TRUTH, rows)
    (e,) = episodes(truth, None, reach_m=200.0)
    assert e.turn == "turned" and abs(e.heading_change_deg - math.degrees(math.atan2(0.8, -0.6))) < 1e-6


def test_narrate_states_the_numbers(tmp_path):
    from tools.reports.loss_episodes import episodes, narrate

    truth, dec = _run(tmp_path)
    text = narrate(classify_run(truth, dec, 200.0, seed=18), episodes(truth, dec, 200.0))
    assert text.startswith("Seed 18, 3 s visible of 12 s.")
    assert "Searching for 2 s before the first fix (prior search)." in text
    assert "After that, 2 losses (7 s unseen in all)." in text
    assert ("At t=5 s, for 3 s: 2 s out of reach, 1 s occluded (out of reach by 35 m at its start), right after "
            "the target turned (90 deg); estimate error 4 m (30 m at its last sample); planner tracking; "
            "re-acquired after 3 s.") in text
    assert ("At t=9 s, for 4 s: out of reach by 400 m, with the target stopped; estimate error 58 m (61 m at its "
            "last sample); planner in the lost-target search; still lost at the end of the run.") in text


def test_narrate_without_losses_and_with_shorter_ones_left_out(tmp_path):
    from tools.reports.loss_episodes import episodes, narrate

    truth = tmp_path / "ok.csv"
    _write(truth, _TRUTH, [[t, 0, 0, 5, 0, 1, 10, 0] for t in range(1, 6)])
    assert narrate(classify_run(truth, None, 200.0, seed=3), episodes(truth, None, 200.0)) == \
        "Seed 3, 5 s visible of 5 s. No loss."
    # losses of 1, 2, 3, 4 s: the 3 longest described, the 1 s one counted
    seen = {1, 3, 6, 10, 15}
    _write(truth, _TRUTH, [[t, 0, 0, 5, 0, int(t in seen), 600, 0] for t in range(1, 16)])
    text = narrate(classify_run(truth, None, 200.0, seed=3), episodes(truth, None, 200.0))
    assert "4 losses (10 s unseen in all)." in text
    assert "At t=2 s" not in text and "At t=4 s, for 2 s" in text and "At t=11 s, for 4 s" in text
    assert text.endswith("1 shorter loss (1 s in all) not described.")


def test_episode_table_caps_at_the_longest(tmp_path):
    from tools.reports.loss_episodes import episode_table, episodes

    truth = tmp_path / "many.csv"
    # 10 episodes of 1 s (t=2, 4, ..., 18) and one of 3 s (t=20-22), then seen at 23
    unseen = {*range(2, 19, 2), 20, 21, 22}
    _write(truth, _TRUTH, [[t, 0, 0, 5, 0, int(t not in unseen), 600, 0] for t in range(1, 24)])
    eps = episodes(truth, None, 200.0)
    assert len(eps) == 10
    lines = episode_table(eps, cap=8)
    body = [ln for ln in lines[2:] if ln.startswith("| ")]
    assert len(body) == 8 and body[0].startswith("| 2 | 3 | 1 |") and body[-1].startswith("| 20 | 23 | 3 |")
    assert not any(ln.startswith(("| 16 |", "| 18 |")) for ln in body)  # ties: the earlier ones kept
    assert lines[-1] == "2 shorter episodes (2 s in all) left out."


def test_cli_episodes_section(tmp_path, capsys):
    import shutil

    from tools.reports.loss_analysis import main

    root = tmp_path / "bench"
    (root / "runs").mkdir(parents=True)
    (root / "scenarios").mkdir()
    shutil.copy(REPO / "uavworld" / "scenarios" / "sparse.toml",
                root / "scenarios" / "sc.toml")  # footprint radius 200 m
    _write(root / "summary.csv", ["scenario", "method", "seed", "visible_s"], [["sc", "cro", 0, 9], ["sc", "cro", 1, 3]])
    _run(root / "runs", "sc_cro_seed1")
    out = tmp_path / "loss.md"
    assert main([str(root), "--episodes", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert out.read_text(encoding="utf-8") == text
    assert "| sc | cro | 1 | 3 | 9 | 2 | 1 | 0 | 6 | 4 |" in text
    assert "### sc / cro, seed 1" in text and "Searching for 2 s before the first fix (prior search)." in text
    assert "| 5 | 8 | 3 | 0 | 1 | 0 | 2 | track | 4 | 30 | 35 | turned (90 deg) | 3 |" in text
    assert "| 9 | open | 4 | 0 | 0 | 0 | 4 | search lost | 58 | 61 | 400 | stopped | open |" in text
    assert main([str(root)]) == 0
    assert "###" not in capsys.readouterr().out  # without the flag: the table only


def test_a_log_without_a_needed_column_is_a_clear_error(tmp_path):
    import pytest

    from tools.reports.loss_episodes import episodes

    truth = tmp_path / "bad.csv"
    _write(truth, ["t", "target_x", "visible"], [[1, 0, 0]])
    with pytest.raises(ValueError, match=r"bad\.csv: missing column\(s\) target_y"):
        episodes(truth, None, 200.0)


def test_cli_reports_a_malformed_log_and_exits_2(tmp_path, capsys):
    import shutil

    from tools.reports.loss_analysis import main

    root = tmp_path / "bench"
    (root / "runs").mkdir(parents=True)
    (root / "scenarios").mkdir()
    shutil.copy(REPO / "uavworld" / "scenarios" / "sparse.toml",
                root / "scenarios" / "sc.toml")
    _write(root / "summary.csv", ["scenario", "method", "seed", "visible_s"], [["sc", "cro", 0, 9]])
    _write(root / "runs" / "sc_cro_seed0.csv", ["t", "target_x", "target_y", "visible"], [[1, 0, 0, 1]])
    _write(root / "runs" / "sc_cro_seed0_decisions.csv", ["est_err_m"], [[1.0]])
    assert main([str(root), "--episodes"]) == 2
    assert "sc_cro_seed0_decisions.csv: missing column(s) t" in capsys.readouterr().err


# --- a pointable gimbal: the truth log's pointing splits the unseen samples ------------------------------

def test_a_pointable_maps_unseen_samples_are_occluded_mispointed_or_out_of_reach(tmp_path):
    from tools.reports.loss_episodes import episodes
    from uavworld.map import SensorConfig

    truth, dec = tmp_path / "p.csv", tmp_path / "p_decisions.csv"
    head = ["t", "target_x", "target_y", "visible", "uav1_x", "uav1_y", "uav1_z", "uav1_cam_yaw_deg",
            "uav1_cam_pitch_deg"]
    # target at the origin, UAV 200 m up. t=1: 150 m east, camera pointed at the target (west, 53 deg
    # down), not seen: occluded. t=2: same place, camera pointed due north: mispointed (within the
    # 566 m reach the 600 m range leaves). t=3: 1500 m east, pointed at it: out of reach (range). t=4: seen.
    down = -math.degrees(math.atan2(200.0 - 0.5, 150.0))
    _write(truth, head, [[1, 0, 0, 0, 150, 0, 200, -90.0, down], [2, 0, 0, 0, 150, 0, 200, 0.0, -30.0],
                         [3, 0, 0, 0, 1500, 0, 200, -90.0, -10.0], [4, 0, 0, 1, 150, 0, 200, -90.0, down]])
    _write(dec, ["t", "est_err_m", "no_target_estimate"], [[t, 2.0, ""] for t in range(4)])
    g = SensorConfig(fov_half_angle_deg=20.0, gimbal="pointable", max_tilt_deg=60.0, max_range_m=600.0)
    loss = classify_run(truth, dec, reach_m=73.0, pointed=g)
    assert (loss.searching, loss.occluded, loss.mispointed, loss.out_of_reach) == (0, 1, 1, 1)
    # without the gimbal, the 73 m nadir footprint: everything out of reach
    nadir = classify_run(truth, dec, reach_m=73.0)
    assert (nadir.occluded, nadir.mispointed, nadir.out_of_reach) == (0, 0, 3)
    (ep,) = episodes(truth, dec, 73.0, g)
    assert (ep.occluded, ep.mispointed, ep.out_of_reach, ep.end_t) == (1, 1, 1, 4.0)
    # a pointable analysis of a log without the pointing columns is a clear error
    plain = tmp_path / "plain.csv"
    _write(plain, ["t", "target_x", "target_y", "visible", "uav1_x", "uav1_y"], [[1, 0, 0, 0, 10, 0]])
    with pytest.raises(ValueError, match="uav1_z"):
        classify_run(plain, None, 73.0, pointed=g)


def test_per_family_worst_runs_span_the_maps_of_a_family_and_its_sensor(tmp_path):
    from tools.reports.loss_analysis import family_of

    assert family_of("dense-pointable-m3") == "dense-pointable" and family_of("urban1") == "urban1"
    s = tmp_path / "summary.csv"
    _write(s, ["scenario", "method", "seed", "visible_s"], [
        ["dense-m0", "cro", 0, 90], ["dense-m1", "cro", 0, 80], ["dense-m2", "cro", 1, 80],
        ["dense-pointable-m0", "cro", 0, 70], ["dense-pointable-m4", "cro", 2, 95]])
    assert worst_runs(s, None, per_family=True) == [("dense-m1", "cro", 0, 80.0), ("dense-pointable-m0", "cro", 0, 70.0)]
    assert len(worst_runs(s, None)) == 5
