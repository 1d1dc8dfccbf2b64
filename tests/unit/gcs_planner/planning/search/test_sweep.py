"""The sweep: a receding-horizon coverage plan that sees more new ground than loitering on goals."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.search.searcher import SearchConfig, Searcher
from tests.unit.gcs_planner.planning.search.test_belief import _fly, _obs
from uavworld.map import load_map


@pytest.mark.parametrize("name", ["urban1", "oldtown"])
def test_the_sweep_sees_more_new_ground_than_the_goals_and_keeps_apart(name: str) -> None:
    city = load_map(name)
    sweep = Searcher(city, SearchConfig(prior_plan="sweep"), 15.0, 1.0)
    goals = Searcher(city, SearchConfig(prior_plan="goals"), 15.0, 1.0)
    sweep_cover, sweep_sep = _fly(city, lambda t, f: sweep.rolls(t, f, "prior")[0], seconds=60)
    goals_cover, _ = _fly(city, lambda t, f: goals.rolls(t, f, "prior")[0], seconds=60)
    assert sweep_sep > city.vehicle.min_separation_m
    assert sweep_cover > goals_cover + 0.05


def test_uavs_side_by_side_sweep_apart_and_a_cleared_neighbourhood_sends_a_uav_to_the_mass() -> None:
    city = load_map("urban1")
    cx, cy = city.area.center
    fleet = FleetState.from_obs(_obs(city, [(cx - 150.0, cy), (cx, cy), (cx + 150.0, cy)]))
    s = Searcher(city, SearchConfig(), 15.0, 1.0)
    _roll, info = s.rolls(0.0, fleet, "prior")
    assert info["search_plan"] == "sweep"
    heads = np.array(list(s._headings.values()))
    assert len({round(math.degrees(float(h))) % 360 for h in heads}) == 3  # three ways, not one
    # All the mass in one far corner: the UAV there-most heads for it.
    b = s.belief
    assert b is not None
    corner = np.array([city.area.x_min + 200.0, city.area.y_min + 200.0])
    d = np.hypot(b.cells_xy[:, 0] - corner[0], b.cells_xy[:, 1] - corner[1])
    p = np.zeros(b.cells_xy.shape[0])
    p[d < 150.0] = 1.0
    b.p[:] = 0.0
    b.p[b.support] = p / p.sum()
    s2 = Searcher(city, SearchConfig(), 15.0, 1.0)
    s2.belief = b
    s2.mode = "prior"
    s2._t_s = 0.0
    _roll, info = s2.rolls(0.0, fleet, "prior")
    goals = info["search_goals"]
    assert np.min(np.hypot(*(goals - corner).T)) < 250.0


def test_sweep_settings_are_checked() -> None:
    for bad in ({"prior_plan": "spiral"}, {"sweep_headings": 0}, {"sweep_discount": 0.0}, {"sweep_min_gain": 1.0}):
        with pytest.raises(ValueError):
            dataclasses.replace(SearchConfig(), **bad)
