"""sim_vehicle.separation: the closest approach between ticks, unknown UAVs, the summary."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sim_vehicle.separation import SeparationMonitor, summary_path, write_summary


def test_closest_approach_between_ticks_is_found_not_only_at_the_ticks() -> None:
    m = SeparationMonitor([1, 2, 3])
    far = [5000.0, 0.0, 200.0]
    m.update(0.0, np.array([[-10.0, 0.0, 200.0], [10.0, 30.0, 200.0], far]))
    m.update(0.02, np.array([[10.0, 0.0, 200.0], [-10.0, 30.0, 200.0], far]))  # they pass 30 m apart mid-tick
    assert m.minimum_m == pytest.approx(30.0)
    s = m.summary()
    assert s["min_separation_sysids"] == [1, 2] and s["min_separation_t_s"] == pytest.approx(0.01)
    assert [p["sysids"] for p in s["pairs"]] == [[1, 2], [1, 3], [2, 3]]


def test_unknown_positions_take_no_part_until_known() -> None:
    m = SeparationMonitor([1, 2])
    m.update(0.0, np.array([[0.0, 0.0, 0.0], [math.nan] * 3]))
    assert math.isnan(m.minimum_m) and m.summary()["min_separation_m"] is None
    m.update(0.02, np.array([[0.0, 0.0, 0.0], [0.0, 80.0, 0.0]]))  # known now: from here, not from NaN
    m.update(0.04, np.array([[0.0, 0.0, 0.0], [0.0, 60.0, 0.0]]))
    assert m.minimum_m == pytest.approx(60.0)


def test_summary_file_sits_next_to_the_truth_log(tmp_path) -> None:
    m = SeparationMonitor([4, 7])
    m.update(1.0, np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]]))
    path = summary_path(tmp_path / "truth.csv")
    assert path.name == "truth.csv.summary.json"
    write_summary(path, m, {"source": "test"})
    data = json.loads(path.read_text())
    assert data["source"] == "test" and data["min_separation_m"] == 5.0 and data["min_separation_sysids"] == [4, 7]


def test_the_simulated_fleet_measures_its_own_true_separation_every_tick() -> None:
    from sim_vehicle.config import SimConfig
    from sim_vehicle.scenario import load_scenario
    from tests.helpers.fleet import wired_fleet

    fleet, _ = wired_fleet(SimConfig(scenario=load_scenario("urban1"), count=3, truth_duration_s=20.0))
    at_ticks = math.inf
    for _ in range(int(round(30.0 / fleet.world.dt_phys))):
        fleet.tick()
        if fleet.world.t_s <= 20.0 + 1e-9:
            p = fleet.world.positions
            at_ticks = min(at_ticks, *(float(np.linalg.norm(p[i] - p[j])) for i, j in ((0, 1), (0, 2), (1, 2))))
    assert at_ticks - 1.0 <= fleet.separation.minimum_m <= at_ticks  # between ticks it can only be closer
    assert fleet.separation.summary()["min_separation_t_s"] <= 20.0  # the truth window only
