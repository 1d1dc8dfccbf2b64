"""Ground-target route: free ground only, constant speed, turns, seeded."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim_vehicle.scenario import Scenario, load_scenario
from sim_vehicle.target import TargetRoute
from tools.scenario_gen import generate_scenario

DURATION_S = 300.0
DT_S = 0.1


def sample(route: TargetRoute, duration_s: float = DURATION_S, dt_s: float = DT_S) -> tuple[np.ndarray, np.ndarray]:
    ts = np.arange(0.0, duration_s + 1e-9, dt_s)
    pos = np.empty((ts.size, 2))
    vel = np.empty((ts.size, 2))
    for k, t in enumerate(ts):
        pos[k], vel[k] = route.state_at(float(t))
    return pos, vel


def scenarios() -> list[tuple[str, Scenario]]:
    out = [(n, load_scenario(n)) for n in ("urban1", "urban2")]
    out += [(f"gen{s}", generate_scenario(s)) for s in (101, 202, 303)]
    # No start in the file: the route starts at a seeded random free point.
    u1 = out[0][1]
    out.append(("urban1-nostart", replace(u1, target=replace(u1.target, start_x=None, start_y=None))))
    return out


SCENARIOS = scenarios()


@pytest.mark.parametrize("name, sc", SCENARIOS, ids=[n for n, _ in SCENARIOS])
def test_route_stays_on_free_ground_at_constant_speed(name: str, sc: Scenario) -> None:
    route = TargetRoute(sc, np.random.default_rng(7))
    pos, vel = sample(route)
    b = sc.buildings
    inside = ((b[None, :, 0] <= pos[:, None, 0]) & (pos[:, None, 0] <= b[None, :, 2])
              & (b[None, :, 1] <= pos[:, None, 1]) & (pos[:, None, 1] <= b[None, :, 3]))
    assert not inside.any(), f"{name}: target inside a building at samples {np.nonzero(inside.any(1))[0][:5]}"
    # Straight segments between samples also stay off the buildings (the route never cuts a corner).
    wp = route.waypoints
    for a, c in zip(wp[:-1], wp[1:]):
        s = np.linspace(0.0, 1.0, int(np.linalg.norm(c - a)) + 2)[:, None]
        p = a + s * (c - a)
        hit = ((b[None, :, 0] <= p[:, None, 0]) & (p[:, None, 0] <= b[None, :, 2])
               & (b[None, :, 1] <= p[:, None, 1]) & (p[:, None, 1] <= b[None, :, 3]))
        assert not hit.any(), name
    a = sc.area
    assert np.all((pos[:, 0] >= a.x_min) & (pos[:, 0] <= a.x_max) & (pos[:, 1] >= a.y_min) & (pos[:, 1] <= a.y_max))
    speed = sc.target.speed_mps
    assert np.allclose(np.linalg.norm(vel, axis=1), speed, rtol=1e-12)
    step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert np.all(step <= speed * DT_S + 1e-9)  # chord never longer than the arc driven
    # Away from the vertices the displacement per sample is exactly speed * dt.
    assert np.mean(np.isclose(step, speed * DT_S, rtol=1e-9)) > 0.95


@pytest.mark.parametrize("name, sc", SCENARIOS[:2], ids=[n for n, _ in SCENARIOS[:2]])
def test_route_has_turns(name: str, sc: Scenario) -> None:
    route = TargetRoute(sc, np.random.default_rng(1))
    route.state_at(DURATION_S)
    wp = route.waypoints
    d = np.diff(wp, axis=0)
    hdg = np.arctan2(d[:, 0], d[:, 1])
    turns = np.abs((np.diff(hdg) + math.pi) % (2 * math.pi) - math.pi)
    assert np.count_nonzero(turns > math.radians(20.0)) >= 4  # several real turns in 300 s


def test_same_seed_same_route_different_seed_different() -> None:
    sc = load_scenario("urban1")
    p1, _ = sample(TargetRoute(sc, np.random.default_rng(5)), 120.0, 1.0)
    p2, _ = sample(TargetRoute(sc, np.random.default_rng(5)), 120.0, 1.0)
    p3, _ = sample(TargetRoute(sc, np.random.default_rng(6)), 120.0, 1.0)
    assert np.array_equal(p1, p2)
    assert not np.allclose(p1, p3)


def test_start_is_the_scenario_start_and_out_of_order_queries_agree() -> None:
    sc = load_scenario("urban2")
    route = TargetRoute(sc, np.random.default_rng(3))
    p0, _ = route.state_at(0.0)
    assert tuple(p0) == (sc.target.start_x, sc.target.start_y)
    late, _ = route.state_at(200.0)
    early, _ = route.state_at(50.0)
    fresh = TargetRoute(sc, np.random.default_rng(3))
    assert np.array_equal(fresh.state_at(50.0)[0], early)
    assert np.array_equal(fresh.state_at(200.0)[0], late)


def inside_any(pos: np.ndarray, b: np.ndarray) -> np.ndarray:
    return ((b[None, :, 0] < pos[:, None, 0]) & (pos[:, None, 0] < b[None, :, 2])
            & (b[None, :, 1] < pos[:, None, 1]) & (pos[:, None, 1] < b[None, :, 3])).any(axis=1)


def margin_starts(sc: Scenario, count: int, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Start points 0.2-9.5 m from a building wall (inside the 10 m street margin)."""
    b = sc.buildings
    out: list[tuple[float, float]] = []
    while len(out) < count:
        x0, y0, x1, y1, _ = b[rng.integers(len(b))]
        d = rng.uniform(0.2, 9.5)
        side = rng.integers(4)
        p = [(x0 - d, rng.uniform(y0 - 5, y1 + 5)), (x1 + d, rng.uniform(y0 - 5, y1 + 5)),
             (rng.uniform(x0 - 5, x1 + 5), y0 - d), (rng.uniform(x0 - 5, x1 + 5), y1 + d)][side]
        a = sc.area
        if a.x_min < p[0] < a.x_max and a.y_min < p[1] < a.y_max and not inside_any(np.array([p]), b)[0]:
            out.append((float(p[0]), float(p[1])))
    return out


def test_start_inside_the_street_margin_never_cuts_through_a_building() -> None:
    sc = load_scenario("urban1")
    # A start 1.3 m north of building 27, near the area's north edge: no grid cell north of
    # it is free, so the route has to leave around the corner (it used to cut through it).
    starts = [(513.2314503301402, 1479.8688734895122)]
    starts += margin_starts(sc, 40, np.random.default_rng(2024))
    for k, (x, y) in enumerate(starts):
        s2 = replace(sc, target=replace(sc.target, start_x=x, start_y=y))
        route = TargetRoute(s2, np.random.default_rng(k))
        pos, _ = sample(route, 20.0, 0.05)
        assert tuple(pos[0]) == (x, y)
        assert not inside_any(pos, sc.buildings).any(), f"start {(x, y)} (seed {k}) enters a building"
