"""tools.benchmark: a tiny leaderboard end to end, resume, and the statistics."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

import tools.campaigns.experiment as experiment
from tests.helpers.determinism import check_seed_determinism
from tools.campaigns import benchmark
from tools.reports.benchmark_stats import (
    LEADERBOARD_COLUMNS,
    bootstrap_ci,
    family_of,
    occlusion_gaps,
)

TINY = ["--families", "narrow", "--methods", "cro,lgvf", "--seeds", "0", "--duration", "3",
        "--max-evals", "40", "--no-progress", "--maps-per-family", "1"]


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="", encoding="utf-8") as fh:
        r = csv.DictReader(fh)
        return list(r.fieldnames or ()), list(r)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    assert benchmark.main(TINY + ["--out", str(out)]) == 0
    return out


def test_tiny_benchmark_writes_the_leaderboard(tiny: Path) -> None:
    cols, rows = read_rows(tiny / "leaderboard.csv")
    assert tuple(cols) == LEADERBOARD_COLUMNS
    assert [(r["family"], r["method"]) for r in rows] == [("narrow", "cro"), ("narrow", "lgvf")]
    for r in rows:
        assert r["runs"] == "1" and r["maps"] == "1"
        assert 0.0 <= float(r["vis_min_s"]) <= float(r["vis_mean_s"]) <= 3.0
        assert float(r["vis_ci_lo_s"]) <= float(r["vis_mean_s"]) <= float(r["vis_ci_hi_s"])
        assert float(r["decision_ms_p50"]) <= float(r["decision_ms_p95"])
    cro, lgvf = rows
    assert 0 < float(cro["nfev_per_decision"]) <= 40 and float(lgvf["nfev_per_decision"]) == 0.0
    md = (tiny / "leaderboard.md").read_text(encoding="utf-8")
    assert "## narrow (1 map)" in md and "| CRO | 1 |" in md and "| LGVF | 1 |" in md
    for head in ("Visibility mean (s) [95 % CI]", "Longest gap (s)", "Re-acquire median / p95 (s)", "Min sep (m)",
                 "Join (s)", "First fix mean (s) [95 % CI]", "First fix median / max (s)", "Found",
                 "Runs < 50 m", "Decision p50 / p95 (ms)", "Evals / decision"):
        assert head in md
    assert "40 cost evaluations per decision" in md and "footprint radius 138 m" in md
    assert (tiny / "figures" / "visibility.png").is_file()
    assert len(list((tiny / "figures").glob("topview_narrow-m0_*.png"))) == 1
    assert (tiny / "maps" / "narrow-m0.toml").is_file()


def test_resume_skips_done_runs_and_runs_only_new_ones(tiny: Path, monkeypatch) -> None:
    before = (tiny / "leaderboard.csv").read_text(encoding="utf-8")
    calls: list[str] = []

    def no_rerun(spec):
        raise AssertionError(f"{spec.run_name} ran again")

    monkeypatch.setattr(experiment, "run_one", no_rerun)
    assert benchmark.main(TINY + ["--out", str(tiny)]) == 0
    assert (tiny / "leaderboard.csv").read_text(encoding="utf-8") == before
    from tools.closed_loop import run_one

    def counting(spec):
        calls.append(spec.run_name)
        return run_one(spec)

    monkeypatch.setattr(experiment, "run_one", counting)
    args = [a if a != "0" else "0-1" for a in TINY]  # one more seed
    assert benchmark.main(args + ["--out", str(tiny)]) == 0
    assert sorted(calls) == ["narrow-m0_cro_seed1", "narrow-m0_lgvf_seed1"]
    _, rows = read_rows(tiny / "leaderboard.csv")
    assert [r["runs"] for r in rows] == ["2", "2"]
    # Other result-changing options are refused rather than mixed in.
    with pytest.raises(SystemExit):
        benchmark.main([a if a != "3" else "4" for a in TINY] + ["--out", str(tiny)])


def test_bootstrap_interval_is_deterministic() -> None:
    v = np.random.default_rng(3).uniform(60, 100, 20)
    a = check_seed_determinism(lambda seed: bootstrap_ci(v, seed=seed), 0, other_seed=1).same[0]
    assert a[0] < v.mean() < a[1] and a[1] - a[0] < 0.6 * np.ptp(v)
    assert bootstrap_ci([88.0], seed=0) == (88.0, 88.0)
    assert all(np.isnan(bootstrap_ci([], seed=0)))


def test_occlusion_gaps_and_reacquisition() -> None:
    vis = [0, 0, 1, 1, 0, 0, 0, 1, 0, 1, 1, 0, 0]
    longest, recovered, open_losses = occlusion_gaps(vis, 1.0)
    assert longest == 3.0 and recovered == [3.0, 1.0] and open_losses == 1
    assert occlusion_gaps([1, 1, 1], 0.5) == (0.0, [], 0)
    assert occlusion_gaps([0, 0], 1.0) == (2.0, [], 0)  # never seen: a gap, not a loss
    assert family_of("downtown-m3") == "downtown" and family_of("urban1") == "urban1"


def test_oracle_fixes_are_a_labelled_diagnostic_that_always_knows_the_target(tmp_path: Path) -> None:
    """--oracle-fixes: a noise-free fix every report, seen or not; the leaderboard says it is no result."""
    out = tmp_path / "oracle"
    args = ["--families", "dense", "--methods", "cro", "--seeds", "0", "--duration", "6", "--max-evals", "40",
            "--no-progress", "--no-figures"]
    assert benchmark.main(args + ["--oracle-fixes", "--out", str(out)]) == 0
    _, dec = read_rows(out / "runs" / "dense-m0_cro_seed0_decisions.csv")
    _, truth = read_rows(out / "runs" / "dense-m0_cro_seed0.csv")
    assert all(int(r["n_fixes"]) >= 1 for r in dec)  # dense seed 0 starts unseen: cameras give nothing
    assert all(float(r["est_err_m"]) < 5.0 for r in dec)
    assert not any(r["visible"] == "1" for r in truth[:2])
    assert "DIAGNOSTIC (`--oracle-fixes`), not a result" in (out / "leaderboard.md").read_text(encoding="utf-8")
    with pytest.raises(SystemExit):  # the same directory without the flag is another benchmark
        benchmark.main(args + ["--out", str(out)])


def test_five_maps_per_family_by_default() -> None:
    assert benchmark.make_parser().parse_args(["--out", "x"]).maps_per_family == 5


def test_a_late_join_with_an_independent_target_reports_its_first_fix(tmp_path: Path) -> None:
    out = tmp_path / "join"
    args = ["--families", "sparse", "--methods", "lgvf", "--seeds", "0-1", "--duration", "30", "--no-progress",
            "--maps-per-family", "1", "--join-at", "5", "--target-origin", "uniform", "--no-figures"]
    assert benchmark.main(args + ["--out", str(out)]) == 0
    _, runs = read_rows(out / "summary.csv")
    assert [float(r["join_s"]) for r in runs] == [5.0, 5.0]
    _, rows = read_rows(out / "leaderboard.csv")
    (row,) = rows
    assert float(row["join_s"]) == 5.0
    found = [float(r["first_fix_s"]) for r in runs if r["found"] == "1"]
    assert int(row["found"]) == len(found)
    if found:
        assert float(row["first_fix_median_s"]) == pytest.approx(float(np.median(found)))
        assert float(row["first_fix_max_s"]) == max(found) <= 30.0
    # Another join time in the same directory is refused (its runs are not comparable).
    with pytest.raises(SystemExit):
        benchmark.main(args[:-4] + ["--join-at", "6", "--target-origin", "uniform", "--no-figures", "--out", str(out)])


def test_both_sensors_side_by_side(tmp_path: Path) -> None:
    argv = ["--families", "narrow", "--methods", "lgvf", "--seeds", "0", "--duration", "3", "--no-progress",
            "--no-figures", "--sensor", "nadir,pointable", "--maps-per-family", "1", "--out", str(tmp_path)]
    assert benchmark.main(argv) == 0
    _, rows = read_rows(tmp_path / "leaderboard.csv")
    assert [(r["family"], r["method"]) for r in rows] == [("narrow", "lgvf"), ("narrow-pointable", "lgvf")]
    nadir = (tmp_path / "maps" / "narrow-m0.toml").read_text(encoding="utf-8")
    point = (tmp_path / "maps" / "narrow-pointable-m0.toml").read_text(encoding="utf-8")
    assert 'gimbal = "pointable"' in point and "gimbal" not in nadir
    md = (tmp_path / "leaderboard.md").read_text(encoding="utf-8")
    assert "## narrow (1 map)" in md and "## narrow-pointable" not in md
    assert "| Method | Sensor | Runs |" in md and "| LGVF | nadir | 1 |" in md and "| LGVF | pointable | 1 |" in md
    runs = list((tmp_path / "runs").rglob("*pointable*"))
    assert runs  # the pointable map's runs, whose truth logs carry the cameras' pointing
    with pytest.raises(SystemExit):
        benchmark.main(argv[:-2] + ["--sensor", "fisheye", "--out", str(tmp_path / "x")])
