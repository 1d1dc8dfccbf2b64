"""Closed-loop experiments (tools.experiment) and reports (tools.report), end to end.

Short runs (a few seconds of sim time) on the built-in urban1 with the real planner
(``lgvf`` and ``cro`` at a small budget) check the output contract; a tiny test-only planner
(defined here, never shipped) makes the process-pool and Dask comparisons cheap.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.contract import Decision
from sim_vehicle.scenario import load_scenario
from sim_vehicle.truth_log import truth_log_header
from tests.helpers.determinism import (
    assert_differ,
    assert_identical,
    assert_same_outcome,
    csv_rows,
    file_bytes,
)
from tools.campaigns import experiment
from tools.closed_loop import SUMMARY_COLUMNS
from tools.reports import report
from uavworld.map import CityMap
from uavworld.visibility import visible

pytestmark = pytest.mark.integration

DURATION_S = 6.0
TEST_FACTORY = "tests.integration.test_experiment:make_test_planner"


class _PursuitPlanner:
    """Test-only planner: steer each UAV at the latest fix, plus seeded noise (exercises the RNG)."""

    method = "pursuit"

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.last: np.ndarray | None = None

    def decide(self, t_s, uavs, fixes):  # type: ignore[no-untyped-def]
        if fixes:
            self.last = np.mean([f.position for f in fixes], axis=0)
        n, L = len(uavs), 5
        cmd = np.zeros(n)
        for i, u in enumerate(uavs):
            noise = 0.05 * self.rng.normal()
            if self.last is not None:
                brg = math.atan2(self.last[0] - u.east, self.last[1] - u.north)
                err = (brg - u.yaw_rad + math.pi) % (2 * math.pi) - math.pi
                cmd[i] = np.clip(1.5 * err + noise, -u.roll_limit_rad, u.roll_limit_rad)
            else:
                cmd[i] = noise
        tp = np.zeros((L, 2)) if self.last is None else np.tile(self.last[:2], (L, 1))
        est = np.zeros(6)
        est[:2] = tp[0]
        return Decision(t_s, tuple(u.sysid for u in uavs), cmd, np.tile(cmd[:, None], (1, L)),
                        np.zeros((n, L, 2)), tp, np.tile(np.eye(2), (L, 1, 1)), est, np.eye(6),
                        float(np.abs(cmd).sum()), 1)


class _WindRecordingPlanner(_PursuitPlanner):
    """The pursuit planner that also reports the wind the ground station was given."""

    def decide(self, t_s, uavs, fixes):  # type: ignore[no-untyped-def]
        d = super().decide(t_s, uavs, fixes)
        for u in uavs:
            d.info[f"uav{u.sysid}_wind_e"] = u.wind_east_mps
            d.info[f"uav{u.sysid}_wind_n"] = u.wind_north_mps
        return d


def make_test_planner(method, scenario, rng, config=None):  # type: ignore[no-untyped-def]
    # The planner side is handed the map only, as the live ground station (never the truth).
    if not isinstance(scenario, CityMap):
        raise TypeError(f"planner factory got {type(scenario).__name__}, not the CityMap")
    return (_WindRecordingPlanner if method == "wind" else _PursuitPlanner)(rng)


def _decision_log(name: str) -> bool:
    """True for a run's decision log (it holds solve times: wall clock, not part of the run)."""
    return name.endswith("_decisions.csv")


def _read(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="", encoding="utf-8") as fh:
        r = csv.DictReader(fh)
        return list(r.fieldnames or []), list(r)


@pytest.fixture(scope="module")
def real_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """urban1, lgvf and cro (200 evaluations per decision), seeds 0-1, 6 s of sim time."""
    out = tmp_path_factory.mktemp("exp")
    rc = experiment.main(["--scenario", "urban1", "--method", "lgvf,cro", "--seeds", "0-1", "--out", str(out),
                          "--duration", str(DURATION_S), "--max-evals", "200", "--no-progress",
                          "--convergence-at", "3", "--convergence-methods", "cro,random",
                          "--convergence-reps", "2", "--variant", "cro-c1=cro:c1=0.4"])
    assert rc == 0
    return out


def test_summary_contract(real_run: Path) -> None:
    cols, rows = _read(real_run / "summary.csv")
    assert tuple(cols[: len(SUMMARY_COLUMNS)]) == SUMMARY_COLUMNS
    assert [(r["method"], r["seed"]) for r in rows] == [("lgvf", "0"), ("lgvf", "1"), ("cro", "0"), ("cro", "1"),
                                                         ("cro-c1", "0"), ("cro-c1", "1")]
    for r in rows:
        assert r["scenario"] == "urban1"
        assert int(r["rows"]) == int(DURATION_S)
        nfev = float(r["nfev_per_decision"])
        assert (nfev == 0.0) if r["method"] == "lgvf" else (0 < nfev <= 200)
        assert 0 < float(r["min_sep_m"]) <= float(r["max_sep_m"])
        assert float(r["decision_ms_p50"]) <= float(r["decision_ms_p95"])
    # the variant is CRO with c1 = 0.4: same world, other plans
    _, a = _read(real_run / "runs" / "urban1_cro_seed0_decisions.csv")
    _, b = _read(real_run / "runs" / "urban1_cro-c1_seed0_decisions.csv")
    assert [r["cost"] for r in a] != [r["cost"] for r in b]


def test_truth_logs_match_camera_model(real_run: Path) -> None:
    sc = load_scenario("urban1")
    _, summary = _read(real_run / "summary.csv")
    ts = sc.timing.sample_time_s
    targets = {}
    for s in summary:
        name = f"urban1_{s['method']}_seed{s['seed']}"
        cols, rows = _read(real_run / "runs" / f"{name}.csv")
        assert cols == truth_log_header(sc.n_uavs)  # exactly the sim-vehicle --truth-log format
        assert [float(r["t"]) for r in rows] == pytest.approx([ts * (k + 1) for k in range(int(DURATION_S / ts))])
        n_vis = sum(int(r["visible"]) for r in rows)
        assert float(s["visible_s"]) == pytest.approx(ts * n_vis)
        for r in rows:
            uav = np.array([[float(r[f"uav{i}_{a}"]) for a in "xyz"] for i in range(1, sc.n_uavs + 1)])
            tgt = np.array([float(r["target_x"]), float(r["target_y"])])
            sees = visible(uav, tgt[None, :], sc.buildings, sc.sensor.tan_fov)
            assert int(r["visible"]) == int(sees.any()), f"{name} t={r['t']}"
            assert [int(r[f"uav{i}_sees"]) for i in range(1, sc.n_uavs + 1)] == sees.astype(int).tolist()
        targets.setdefault(s["seed"], []).append([(r["target_x"], r["target_y"]) for r in rows])
        dcols, drows = _read(real_run / "runs" / f"{name}_decisions.csv")
        assert dcols[:4] == ["t", "cost", "nfev", "solve_ms"]
        assert [float(d["t"]) for d in drows] == pytest.approx([ts * k for k in range(int(DURATION_S / ts))])
    # every method sees the same world for the same seed; another seed is another world
    for seed, paths in targets.items():
        for k, p in enumerate(paths[1:], start=2):
            assert_identical(paths[0], p, what=f"seed {seed}: the target path of method {k}")
    assert_differ(targets["0"][0], targets["1"][0], what="seed 1's target path")


def test_convergence_rows(real_run: Path) -> None:
    files = sorted((real_run / "convergence").glob("*.csv"))
    assert [f.name for f in files] == ["urban1_cro_seed0.csv"]  # cro runs, first seed only
    _, rows = _read(files[0])
    assert {r["optimizer"] for r in rows} == {"cro", "random"}
    assert {r["t"] for r in rows} == {"3.0"}
    for opt in ("cro", "random"):
        for rep in ("0", "1"):
            h = [(int(r["nfev"]), float(r["best_cost"])) for r in rows if r["optimizer"] == opt and r["rep"] == rep]
            assert h[-1][0] == 200  # equal budget, spent in full
            assert all(b[1] <= a[1] for a, b in zip(h, h[1:]))  # best-so-far never rises
            assert all(b[0] > a[0] for a, b in zip(h, h[1:]))
    # same initial population: both optimizers' first batch contains the same warm-start row
    first = {opt: min(float(r["best_cost"]) for r in rows if r["optimizer"] == opt and r["rep"] == "0"
                      and int(r["nfev"]) <= 100) for opt in ("cro", "random")}
    assert first["cro"] == pytest.approx(first["random"])


def test_report_tables_and_figures(real_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    assert report.main([str(real_run), "--out", str(out)]) == 0
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "| Performance | CRO | LGVF | cro-c1 |" in md
    for row in ("Mean visibility time (s)", "Maximum visibility time (s)", "Minimum visibility time (s)",
                "Std of visibility time (s)", "Range of visibility time", "Range of relative distances (m)",
                "Runs ever closer than 50 m", "Decision time p95 (ms)"):
        assert f"| {row}" in md
    assert "Paired Wilcoxon signed-rank" in md and "| LGVF | 2 |" in md and "| cro-c1 | 2 |" in md
    expected = {"visibility_urban1.png", "separation_urban1.png", "undetected_urban1.png", "cost_urban1.png",
                "roll_urban1.png", "convergence_urban1.png", "decision_time_urban1.png",
                "topview_urban1_cro.png", "topview_urban1_lgvf.png"}
    assert expected <= {p.name for p in out.glob("*.png")}
    for name in expected:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        assert f"({name})" in md


def test_wilcoxon_handles_ties() -> None:
    t = report.wilcoxon_vs({0: 95.0, 1: 96.0}, {0: 95.0, 1: 96.0}, "ga")
    assert (t.ties, t.pvalue) == (2, 1.0) and "zero" in t.note
    t = report.wilcoxon_vs({s: 95.0 + s % 3 for s in range(10)}, {s: 80.0 + s for s in range(10)}, "lgvf")
    assert t.n_pairs == 10 and t.wins == 10 and t.pvalue < 0.01


def test_workers_and_dask_match_serial(tmp_path: Path) -> None:
    base = ["--scenario", "urban1", "--method", "p1,p2", "--seeds", "0,3", "--duration", "5",
            "--planner-factory", TEST_FACTORY, "--no-progress"]

    def experiment_out(label: str, extra: list[str]) -> dict[str, object]:
        """The run's summary rows (without wall times) and its truth logs, byte for byte."""
        out = tmp_path / label
        assert experiment.main(base + ["--out", str(out)] + extra) == 0
        rows = [{k: v for k, v in r.items() if not k.startswith("decision_ms") and k != "wall_s"}
                for r in csv_rows(out / "summary.csv")]
        return {"summary": rows, "truth_logs": file_bytes(out / "runs", "*.csv", skip=_decision_log)}

    def on_dask() -> dict[str, object]:
        from dask.distributed import LocalCluster

        with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                          dashboard_address=None, host="127.0.0.1") as cluster:
            return experiment_out("dask", ["--dask", cluster.scheduler_address])

    serial, _, _ = assert_same_outcome(lambda: experiment_out("serial", ["--workers", "1"]),
                                       lambda: experiment_out("pool", ["--workers", "2"]), on_dask,
                                       names=("serial", "pool", "dask"))
    assert len(serial["summary"]) == 4 and len(serial["truth_logs"]) == 4


def test_cli_rejects_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        experiment.main(["--scenario", "urban1", "--method", "cro", "--seeds", "5-2", "--out", str(tmp_path)])
    assert "bad seed list" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        experiment.main(["--scenario", str(tmp_path / "nope.toml"), "--method", "cro", "--out", str(tmp_path)])
    assert "no such scenario file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        experiment.main(["--scenario", "urban1", "--method", "croo", "--out", str(tmp_path)])
    assert "unknown method" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        experiment.main(["--scenario", "urban1", "--method", "cro", "--variant", "cro=ga", "--out", str(tmp_path)])
    assert "is a method name" in capsys.readouterr().err
    assert report.main([str(tmp_path / "empty")]) == 2


def test_real_planner_pool_matches_serial(real_run: Path, tmp_path: Path) -> None:
    """cro and lgvf in two spawned worker processes give the serial fixture's truth logs byte for byte."""
    out = tmp_path / "pool"
    assert experiment.main(["--scenario", "urban1", "--method", "cro,lgvf", "--seeds", "0-1", "--out", str(out),
                            "--duration", str(DURATION_S), "--max-evals", "200", "--no-progress",
                            "--workers", "2"]) == 0
    pool = file_bytes(out / "runs", "*.csv", skip=_decision_log)
    assert_identical(file_bytes(real_run / "runs", names=pool), pool, what="the pool's truth logs")
    assert len(pool) == 4 and len(list((out / "runs").glob("*_decisions.csv"))) == 4


def test_resume_keeps_finished_runs(tmp_path: Path) -> None:
    base = ["--scenario", "urban1", "--method", "p1", "--duration", "3", "--planner-factory", TEST_FACTORY,
            "--no-progress", "--out", str(tmp_path)]
    assert experiment.main(base + ["--seeds", "0"]) == 0
    first = tmp_path / "runs" / "urban1_p1_seed0.csv"
    first.write_text(first.read_text() + "", encoding="utf-8")
    stamp = first.stat().st_mtime_ns
    assert experiment.main(base + ["--seeds", "0-1", "--resume"]) == 0
    assert first.stat().st_mtime_ns == stamp  # not run again
    _, rows = _read(tmp_path / "summary.csv")
    assert [r["seed"] for r in rows] == ["0", "1"]
    assert (tmp_path / "runs" / "urban1_p1_seed1.csv").is_file()


def test_any_scenario_file(tmp_path: Path) -> None:
    """A generated scenario file (4 UAVs, 10 buildings) runs and reports like the built-ins."""
    from tools import scenario_gen

    path = tmp_path / "town.toml"
    assert scenario_gen.main(["--seed", "7", "--out", str(path), "--name", "town", "--buildings", "10",
                              "--uavs", "4", "--size", "1000"]) == 0
    out = tmp_path / "exp"
    assert experiment.main(["--scenario", str(path), "--method", "p1", "--seeds", "0", "--duration", "4",
                            "--planner-factory", TEST_FACTORY, "--no-progress", "--out", str(out)]) == 0
    cols, rows = _read(out / "runs" / "town_p1_seed0.csv")
    assert cols == truth_log_header(4) and len(rows) == 4
    assert (out / "scenarios" / "town.toml").read_text(encoding="utf-8") == path.read_text(encoding="utf-8")
    assert report.main([str(out)]) == 0
    assert (out / "report" / "topview_town_p1.png").is_file()


def _windy_file(tmp_path: Path, east: float, north: float) -> Path:
    from importlib import resources

    text = (resources.files("uavworld") / "scenarios" / "urban1.toml").read_text(encoding="utf-8")
    head, sep, tail = text.partition("[wind]\n")
    assert sep, "urban1.toml has a [wind] table"
    tail = tail.split("\n[", 1)[1]
    path = tmp_path / "windy.toml"
    path.write_text(head.replace('name = "urban1"', 'name = "windy"') + "[wind]\n"
                    f"east_mps = {east}\nnorth_mps = {north}\nestimate_noise_mps = 0.5\n"
                    "estimate_settle_s = 2.0\n\n[" + tail, encoding="utf-8")
    return path


def test_windy_scenario_gives_the_planner_the_vehicles_estimate_not_the_truth(tmp_path: Path) -> None:
    """A scenario file with [wind] is a windy run; the planner sees each vehicle's onboard estimate
    (settling from 0, noisy, per vehicle) through the ground station's own filter (10 s), as live,
    never the world's true wind."""
    path = _windy_file(tmp_path, 8.0, -4.0)
    out = tmp_path / "exp"
    assert experiment.main(["--scenario", str(path), "--method", "wind", "--seeds", "0", "--duration", "45",
                            "--planner-factory", TEST_FACTORY, "--no-progress", "--out", str(out)]) == 0
    _, rows = _read(out / "runs" / "windy_wind_seed0_decisions.csv")
    we = np.array([[float(r[f"uav{i}_wind_e"]) for i in (1, 2, 3)] for r in rows])
    wn = np.array([[float(r[f"uav{i}_wind_n"]) for i in (1, 2, 3)] for r in rows])
    assert np.all(np.abs(we[0]) < 2.5) and np.all(np.abs(wn[0]) < 2.5)  # settling from 0 at t = 0
    late = slice(35, None)  # after 5 s settling of the estimate and 3 filter time constants
    assert abs(we[late].mean() - 8.0) < 1.5 and abs(wn[late].mean() + 4.0) < 1.5
    assert not np.all(we[late] == 8.0)  # an estimate with its own error, not the truth
    assert np.ptp(we[-1]) > 0.0  # and one per vehicle
    # The calm built-in: the vehicles' estimates scatter about zero (default estimate noise).
    calm = tmp_path / "calm"
    assert experiment.main(["--scenario", "urban1", "--method", "wind", "--seeds", "0", "--duration", "45",
                            "--planner-factory", TEST_FACTORY, "--no-progress", "--out", str(calm)]) == 0
    _, calm_rows = _read(calm / "runs" / "urban1_wind_seed0_decisions.csv")
    calm_e = np.array([float(r["uav1_wind_e"]) for r in calm_rows])
    assert abs(calm_e[late].mean()) < 2.0 and abs(we[late].mean() - calm_e[late].mean()) > 6.0


def test_roll_lag_option_reaches_the_world(tmp_path: Path) -> None:
    """--roll-lag S flies the vehicles with a hidden roll lag (recorded in the summary); 0 is the default."""
    base = ["--scenario", "urban1", "--method", "p1", "--seeds", "0", "--duration", "6",
            "--planner-factory", TEST_FACTORY, "--no-progress"]
    logs = {}
    for lag in ("0", "1.5"):
        out = tmp_path / f"lag{lag}"
        assert experiment.main(base + ["--out", str(out), "--roll-lag", lag]) == 0
        _, summary = _read(out / "summary.csv")
        assert float(summary[0]["roll_lag_s"]) == float(lag)
        _, logs[lag] = _read(out / "runs" / "urban1_p1_seed0.csv")
    lagged = np.array([abs(float(r["uav1_roll_deg"])) for r in logs["1.5"]])
    prompt = np.array([abs(float(r["uav1_roll_deg"])) for r in logs["0"]])
    assert not np.array_equal(lagged, prompt)
    assert lagged[0] < prompt[0]  # the lagged roll is still building up after the first second
    with pytest.raises(SystemExit):
        experiment.main(base + ["--out", str(tmp_path / "bad"), "--roll-lag", "-1"])


def test_identify_option_puts_the_fit_in_the_summary(tmp_path: Path) -> None:
    """--identify runs the ground station's roll identification in the loop: the summary has the
    fleet's fitted lag, turn gain and margin and the per-vehicle roll_model; a bad --identify-set
    is refused; without --identify none of it."""
    base = ["--scenario", "urban1", "--method", "lgvf", "--seeds", "0", "--duration", "30", "--no-progress",
            "--roll-lag", "1.0"]
    out = tmp_path / "id"
    assert experiment.main(base + ["--out", str(out), "--identify", "--identify-set", "margin_percentile=95"]) == 0
    _, summary = _read(out / "summary.csv")
    models = json.loads(summary[0]["roll_model"])
    assert set(models) == {"1", "2", "3"}
    assert float(summary[0]["id_lag_s"]) > 0.25  # the fit (about 1.25 s) or the advertised 0.25 s, never 0
    plain = tmp_path / "plain"
    assert experiment.main(base + ["--out", str(plain)]) == 0
    _, summary0 = _read(plain / "summary.csv")
    assert "roll_model" not in summary0[0]
    with pytest.raises(SystemExit):
        experiment.main(base + ["--out", str(tmp_path / "bad"), "--identify", "--identify-set", "nope=1"])
