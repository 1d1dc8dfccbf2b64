"""Acquisition in the closed loop: the late join, the independent target start, the figures, the bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.scenario import load_scenario
from sim_vehicle.world import World
from tools.closed_loop import RunSpec, read_scenario_text, run_one
from tools.closed_loop.acquisition import (
    acquisition_metrics,
    independent_target_origin,
    search_bound,
)


def test_first_fix_and_reacquisition_figures() -> None:
    vis = [False, False, True, True, False, False, False, True, False, True, False]
    m = acquisition_metrics(vis, first_fix_t_s=22.4, join_s=20.0, sample_time_s=1.0)
    assert m["first_fix_s"] == pytest.approx(2.4) and m["found"] == 1 and m["join_s"] == 20.0
    # Losses: 3 s and 1 s recovered, the last one open; the unseen start is the acquisition.
    assert m["losses"] == 3 and m["losses_open"] == 1
    assert m["reacquire_median_s"] == 2.0 and m["reacquire_max_s"] == 3.0
    assert m["reacquire_p95_s"] == pytest.approx(np.percentile([3.0, 1.0], 95))
    none = acquisition_metrics([False] * 5, None, 0.0, 1.0)
    assert none["found"] == 0 and math.isnan(none["first_fix_s"]) and none["losses"] == 0
    # A fix already pending at the first decision (heard in the last sample before the join) is 0.
    assert acquisition_metrics([True], 19.6, 20.0, 1.0)["first_fix_s"] == 0.0


def test_the_bound_of_urban1_is_the_issues() -> None:
    b = search_bound(load_scenario("urban1"))
    # 3 x 2 x 200 m x 30 m/s; ~2.06 km2 of free ground: ~57 s for one sweep, ~28.6 s on median.
    assert b["sweep_m2_per_s"] == pytest.approx(36_000.0)
    assert 2.0e6 < b["free_m2"] < 2.1e6
    assert b["full_sweep_s"] == pytest.approx(b["free_m2"] / 36_000.0)
    assert b["perfect_median_s"] == pytest.approx(0.5 * b["full_sweep_s"])


def test_an_independent_start_is_on_the_drivable_ground_and_keeps_the_fleet() -> None:
    sc = load_scenario("urban1")
    free = independent_target_origin(sc)
    assert free.uavs == sc.uavs and free.target.start_x is None
    starts = np.array([World(free, seed=s).target_state()[0] for s in range(8)])
    assert np.unique(starts.round(3), axis=0).shape[0] == 8  # one per seed
    for s, p in enumerate(starts):
        w = World(free, seed=s)
        assert w.route.is_free(p)  # outside every building grown by the street margin
        np.testing.assert_array_equal(w.target_state()[0], p)  # the same seed, the same start


def test_a_late_join_starts_the_duration_at_the_join_and_the_default_is_unchanged() -> None:
    name, text = read_scenario_text("urban1")
    spec = RunSpec(scenario_toml=text, scenario_name=name, method="lgvf", seed=0, duration_s=5.0)
    plain = run_one(spec)
    assert "first_fix_s" not in plain.summary  # the default run's summary has no new columns
    late = run_one(RunSpec(scenario_toml=text, scenario_name=name, method="lgvf", seed=0, duration_s=5.0,
                           join_at_s=12.0))
    rows = late.truth_csv.splitlines()
    t_col = rows[0].split(",").index("t")
    assert float(rows[1].split(",")[t_col]) == pytest.approx(13.0) and len(rows) == 6
    assert late.summary["join_s"] == pytest.approx(12.0) and late.summary["duration_s"] == 5.0
    assert late.decisions[0]["t"] == pytest.approx(12.0)
    with pytest.raises(ValueError, match="join_at_s"):
        RunSpec(scenario_toml=text, scenario_name=name, method="lgvf", seed=0, join_at_s=-1.0)
    with pytest.raises(ValueError, match="target_origin"):
        RunSpec(scenario_toml=text, scenario_name=name, method="lgvf", seed=0, target_origin="near")


def test_the_in_process_own_loiter_is_the_live_simulators() -> None:
    from sim_vehicle.config import SimConfig
    from sim_vehicle.fleet import SimFleet
    from tools.closed_loop.acquisition import own_loiter_nav

    sc = load_scenario("downtown")
    nav = own_loiter_nav(World(sc, seed=0))
    live = SimFleet(SimConfig(scenario=sc, count=sc.n_uavs), boot_unix_s=1.8e9)
    np.testing.assert_array_equal(nav.cx, live.nav.cx)
    np.testing.assert_array_equal(nav.cy, live.nav.cy)
    np.testing.assert_array_equal(nav.radius, live.nav.radius)


def test_a_late_join_reports_the_own_loiters_separation_and_a_join_at_zero_flies_none(
        monkeypatch: pytest.MonkeyPatch) -> None:
    name, text = read_scenario_text("downtown")
    late = run_one(RunSpec(scenario_toml=text, scenario_name=name, method="lgvf", seed=0, duration_s=2.0,
                           join_at_s=40.0))
    # Downtown's start loiters about the start points came 2.5 m apart (at 12.5 s); kept apart, >= 50 m.
    assert late.summary["own_min_sep_m"] >= load_scenario("downtown").vehicle.min_separation_m

    def no_own_loiter(self: World, radius_m: float) -> list[tuple[float, float]]:
        raise AssertionError("a run joined at t = 0 has no own-loiter phase")

    monkeypatch.setattr(World, "own_loiter_centres", no_own_loiter)
    plain = run_one(RunSpec(scenario_toml=text, scenario_name=name, method="lgvf", seed=0, duration_s=2.0))
    assert "own_min_sep_m" not in plain.summary and plain.summary["rows"] == 2
