"""The simulated fleet's own start loiters: circles kept apart until a ground station engages it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.config import SimConfig
from sim_vehicle.fleet import SimFleet
from sim_vehicle.scenario import load_scenario
from sim_vehicle.vehicle.modes import Mode
from sim_vehicle.world import World
from uavworld.guidance import NavKind
from uavworld.loiters import loiter_conflicts


def _fleet(name: str, count: int | None = None) -> SimFleet:
    sc = load_scenario(name)
    return SimFleet(SimConfig(scenario=sc, count=count or sc.n_uavs), boot_unix_s=1.8e9)


def test_the_vehicles_start_loitering_about_the_worlds_own_centres_home_stays_the_start() -> None:
    f = _fleet("downtown")
    w = f.world
    r = f.vehicles[0].loiter_radius()
    centres = w.own_loiter_centres(r)
    assert loiter_conflicts(centres, r, w.scenario.vehicle.min_separation_m) == []
    for i, v in enumerate(f.vehicles):
        assert v.mode == Mode.LOITER and v.loiter_center == centres[i]
        assert (f.nav.kind[i], f.nav.cx[i], f.nav.cy[i]) == (NavKind.LOITER, *centres[i])
        assert v.home == (float(w.east[i]), float(w.north[i]))  # HOME_POSITION and RTL: the start point
    # the centres come from the start states, whenever asked
    f.tick()
    assert w.own_loiter_centres(r) == centres


@pytest.mark.parametrize("name", ["downtown", "sparse", "oldtown", "urban1"])
def test_a_free_running_fleet_keeps_its_minimum_separation_while_it_loiters_on_its_own(name: str) -> None:
    # Before the circles were kept apart: downtown 2.5 m, sparse 9.2 m, oldtown 19.1 m (300 s).
    f = _fleet(name)
    limit = f.world.scenario.vehicle.min_separation_m
    ia, ib = np.triu_indices(f.world.n, k=1)
    closest = math.inf
    for _ in range(int(round(120.0 / f.world.dt_phys))):
        f.tick()
        w = f.world
        closest = min(closest, float(np.hypot(w.east[ia] - w.east[ib], w.north[ia] - w.north[ib]).min()))
    assert closest >= limit


def test_a_param_override_of_the_radius_places_circles_for_that_radius() -> None:
    sc = load_scenario("urban1")
    f = SimFleet(SimConfig(scenario=sc, count=3, params={"WP_LOITER_RAD": -200.0}), boot_unix_s=1.8e9)
    centres = f.world.own_loiter_centres(-200.0)
    assert [v.loiter_center for v in f.vehicles] == centres
    assert loiter_conflicts(centres, 200.0, sc.vehicle.min_separation_m) == []
    assert all(r == -200.0 for r in f.nav.radius)


def test_a_fleet_larger_than_the_map_holds_starts_quickly_and_deterministically() -> None:
    w = World(load_scenario("urban1"), n_uavs=40)
    centres = w.own_loiter_centres(150.0)
    assert len(centres) == 40 and np.isfinite(centres).all()
    assert World(load_scenario("urban1"), n_uavs=40).own_loiter_centres(150.0) == centres
