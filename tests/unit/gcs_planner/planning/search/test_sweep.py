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
def test_the_sweep_sees_as_much_new_ground_as_the_goals_and_keeps_apart(name: str) -> None:
    # urban1's bound: its ~2.06 km2 take 57 s at 3 x 400 m x 30 m/s; no search reaches all of it
    # (occlusion, turns, overlap), the sweep ~79 % in 60 s, as the goals do; on the narrow
    # streets of oldtown the goals' loiter circles see less.
    city = load_map(name)
    sweep = Searcher(city, SearchConfig(prior_plan="sweep"), 15.0, 1.0)
    goals = Searcher(city, SearchConfig(prior_plan="goals"), 15.0, 1.0)
    sweep_cover, sweep_sep = _fly(city, lambda t, f: sweep.rolls(t, f, "prior")[0], seconds=60)
    goals_cover, _ = _fly(city, lambda t, f: goals.rolls(t, f, "prior")[0], seconds=60)
    assert sweep_sep > city.vehicle.min_separation_m
    assert sweep_cover > (0.7 if name == "urban1" else 0.6)
    assert sweep_cover > goals_cover - 0.02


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


def test_refill_brings_mass_back_to_searched_ground_and_is_off_by_default() -> None:
    city = load_map("urban1")

    def searched(refill_s: float):
        from gcs_planner.planning.search.belief import TargetBelief

        b = TargetBelief(city, cell_m=20.0, street_margin_m=5.0, speed_mps=15.0, p_miss=0.2, refill_s=refill_s)
        cx, cy = city.area.center
        d = np.hypot(b.cells_xy[:, 0] - cx, b.cells_xy[:, 1] - cy)
        p = np.where(d < 400.0, 0.0, 1.0)
        b.p[:] = 0.0
        b.p[b.support] = p / p.sum()
        return b, d < 200.0

    plain, inner = searched(0.0)
    refill, _ = searched(30.0)
    for _ in range(10):
        plain.predict(1.0)
        refill.predict(1.0)
    for b in (plain, refill):
        assert math.isclose(b.p.sum(), 1.0, rel_tol=1e-9)
    # The walk has not reached the centre in 10 s; the refill put about 1 - exp(-1/3) of the
    # uniform belief back everywhere, the centre included.
    assert plain.p[plain.support][inner].sum() < 1e-6
    share = inner.sum() / inner.size
    assert refill.p[refill.support][inner].sum() == pytest.approx((1 - math.exp(-10 / 30)) * share, rel=0.05)
    with pytest.raises(ValueError, match="refill_s"):
        SearchConfig(refill_s=-1.0)


def test_the_prior_search_spreads_wider_than_the_lost_search() -> None:
    city = load_map("urban1")
    cx, cy = city.area.center
    fleet = FleetState.from_obs(_obs(city, [(cx - 300.0, cy), (cx, cy - 300.0), (cx + 300.0, cy)]))
    cfg = SearchConfig()
    s = Searcher(city, cfg, 15.0, 1.0)
    s.rolls(0.0, fleet, "prior")
    assert s.belief is not None and s.belief.speed_mps == pytest.approx(15.0 * cfg.prior_spread)
    s.rolls(1.0, fleet, "lost", np.array([cx, cy]), np.eye(2) * 50.0**2)
    assert s.belief.speed_mps == pytest.approx(15.0 * cfg.spread)
    assert cfg.prior_spread > cfg.spread
