"""Ground-target route: free ground only, constant speed, turns, seeded."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from sim_vehicle.free_ground import CELL_M, FINE_CELL_M, free_ground
from sim_vehicle.scenario import (
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
    scenario_to_toml,
)
from sim_vehicle.target import TargetRoute
from sim_vehicle.world import World
from tests.helpers.determinism import assert_differ, assert_identical, check_seed_determinism
from tools.scenario_gen import generate_family, generate_scenario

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
    out += [(f"{f}{s}", generate_family(f, s)) for f, s in (("dense", 4), ("downtown", 5), ("downtown", 6))]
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
    check_seed_determinism(lambda seed: sample(TargetRoute(sc, np.random.default_rng(seed)), 120.0, 1.0)[0],
                           5, other_seed=6, not_even_close=True)


def test_start_is_the_scenario_start_and_out_of_order_queries_agree() -> None:
    sc = load_scenario("urban2")

    def queried(times: tuple[float, ...]) -> dict[float, np.ndarray]:
        route = TargetRoute(sc, np.random.default_rng(3))
        return {t: route.state_at(t)[0] for t in times}

    first = queried((0.0, 200.0, 50.0))
    assert tuple(first[0.0]) == (sc.target.start_x, sc.target.start_y)
    assert_identical({t: first[t] for t in (50.0, 200.0)}, queried((50.0, 200.0)),
                     what="a fresh route queried in time order")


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


# ---------------------------------------------------------------------------- hard maps


def with_buildings(sc: Scenario, boxes: list[list[float]], tmp_path, name: str = "city") -> Scenario:
    """``sc`` with other buildings and no target start, written to and loaded from a file."""
    city = replace(sc.map, buildings=np.array(boxes, dtype=float).reshape(-1, 5))
    path = tmp_path / f"{name}.toml"
    path.write_text(scenario_to_toml(replace(sc, map=city, target=replace(sc.target, start_x=None, start_y=None))),
                    encoding="utf-8")
    return load_scenario(path)


def on_free_ground(route: TargetRoute, sc: Scenario, duration_s: float) -> np.ndarray:
    pos, _ = sample(route, duration_s, 0.5)
    assert not inside_any(pos, sc.buildings).any()
    return pos


def test_thin_street_network_never_fails(tmp_path) -> None:
    # One 40 m street between two blocks: a single line of free cells, 1 % of the area. The
    # original polar proposals found no waypoint on it for some seeds and the run crashed.
    sc = with_buildings(load_scenario("urban1"), [[0, 0, 735, 1500, 50], [775, 0, 1500, 1500, 50]], tmp_path)
    fallback = 0
    for seed in range(10):
        route = TargetRoute(sc, np.random.default_rng(seed))
        pos = on_free_ground(route, sc, 600.0)
        assert np.all((pos[:, 0] > 735) & (pos[:, 0] < 775))
        assert np.ptp(pos[:, 1]) > 300.0  # it drives up and down the street
        fallback += route.fallback_legs
    assert fallback > 0  # the legs the original generator could not make


def grid_blocks(nx: int, ny: int, gap_x: float, gap_y: float, size: float = 1500.0) -> list[list[float]]:
    px, py = size / nx, size / ny
    return [[gap_x / 2 + i * px, gap_y / 2 + j * py, (i + 1) * px - gap_x / 2, (j + 1) * py - gap_y / 2, 60.0]
            for i in range(nx) for j in range(ny)]


def test_disconnected_or_closed_map_is_a_clear_error_naming_the_file(tmp_path) -> None:
    u1 = load_scenario("urban1")  # street_margin_m = 10: streets of 2 x 10 + 5 = 25 m are drivable
    # 105 blocks; the 20 m north-south streets are too narrow to drive: 7 separate streets.
    sc = with_buildings(u1, grid_blocks(15, 7, 20.0, 50.0), tmp_path, "grid105")
    assert len(sc.buildings) == 105
    with pytest.raises(ScenarioError, match=r"grid105\.toml.*disconnected.*2 x street_margin_m \+ 5 m"):
        World(sc, seed=0)
    sc = with_buildings(u1, grid_blocks(15, 7, 20.0, 20.0), tmp_path, "closed")
    with pytest.raises(ScenarioError, match=r"closed\.toml.*no free ground"):
        World(sc, seed=0)
    # The same grid with drivable streets both ways is fine.
    sc = with_buildings(u1, grid_blocks(15, 7, 50.0, 50.0), tmp_path, "open")
    on_free_ground(World(sc, seed=3).route, sc, 300.0)


def test_streets_exactly_twice_the_margin_plus_5_m_are_drivable(tmp_path) -> None:
    u1 = load_scenario("urban1")
    margin = u1.target.street_margin_m
    # Every street 2 x margin + 5 = 25 m wide (the 10 m grid splits this city into pieces).
    sc = with_buildings(u1, grid_blocks(15, 7, 2 * margin + 5.0, 2 * margin + 5.0), tmp_path, "tight")
    route = World(sc, seed=3).route
    assert route.ground.cell_m == FINE_CELL_M and route.ground.connected_share == 1.0
    pos = on_free_ground(route, sc, 300.0)
    # It drives both ways through the grid, not up and down one street.
    assert np.ptp(pos[:, 0]) > 200.0 and np.ptp(pos[:, 1]) > 200.0
    # The route keeps the margin from every wall (the segments are checked on the inflated boxes).
    b = sc.buildings
    dx = np.maximum(np.maximum(b[None, :, 0] - pos[:, None, 0], pos[:, None, 0] - b[None, :, 2]), 0.0)
    dy = np.maximum(np.maximum(b[None, :, 1] - pos[:, None, 1], pos[:, None, 1] - b[None, :, 3]), 0.0)
    assert np.hypot(dx, dy).min() >= margin - 1e-6


def test_maps_connected_on_the_10_m_grid_keep_it() -> None:
    for name in ("urban1", "urban2", "dense", "downtown", "sparse"):
        sc = load_scenario(name)
        g = free_ground(sc.area, sc.buildings, sc.target.street_margin_m)
        assert g.cell_m == CELL_M, name


def test_generated_hard_maps_always_give_a_route() -> None:
    for family in ("dense", "downtown"):
        for seed in range(6):
            sc = generate_family(family, seed)
            on_free_ground(World(sc, seed=seed).route, sc, 200.0)


# ---------------------------------------------------------------------------- evasive target


def evasive(sc: Scenario, **keys: float) -> Scenario:
    return replace(sc, target=replace(sc.target, behaviour="evasive", **keys))


def test_evasive_target_stops_changes_speed_and_turns_back() -> None:
    sc = evasive(load_scenario("urban1"), speed_min_mps=5.0, speed_max_mps=20.0, stop_probability=0.3,
                 stop_s=4.0, speed_hold_s=6.0, uturn_probability=0.3, min_leg_m=100.0, max_leg_m=300.0)
    route = TargetRoute(sc, np.random.default_rng(4))
    pos, vel = sample(route, 400.0, 0.25)
    assert not inside_any(pos, sc.buildings).any()
    speed = np.linalg.norm(vel, axis=1)
    assert np.mean(speed == 0.0) > 0.03  # real stops
    moving = speed[speed > 0]
    assert moving.min() >= 5.0 - 1e-9 and moving.max() <= 20.0 + 1e-9 and np.ptp(moving) > 8.0
    # Position advances by the speed held over each step (stopped: not at all).
    step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert np.all(step <= 20.0 * 0.25 + 1e-9)
    assert np.all(step[(speed[:-1] == 0) & (speed[1:] == 0)] == 0.0)
    wp = route.waypoints
    d = np.diff(wp, axis=0)
    hdg = np.arctan2(d[:, 1], d[:, 0])
    turns = np.degrees(np.abs((np.diff(hdg) + math.pi) % (2 * math.pi) - math.pi))
    assert np.count_nonzero(turns > 150.0) >= 3  # U-turns


def test_evasive_prefers_the_sharpest_turn() -> None:
    # Same route rng, U-turns off: the evasive target's turns at its waypoints are sharper than
    # those of a steady target with the same legs (it keeps the most deviating of 4 branches).
    base = replace(load_scenario("urban2"), target=replace(load_scenario("urban2").target, min_leg_m=100.0, max_leg_m=300.0))
    sharp = []
    for sc in (base, evasive(base, uturn_probability=0.0, stop_probability=0.0)):
        t = []
        for seed in range(4):
            route = TargetRoute(sc, np.random.default_rng(seed))
            route.state_at(600.0)
            d = np.diff(route.waypoints, axis=0)
            h = np.arctan2(d[:, 1], d[:, 0])
            t += list(np.degrees(np.abs((np.diff(h) + math.pi) % (2 * math.pi) - math.pi)))
        sharp.append(np.median(t))
    assert sharp[1] > sharp[0] + 20.0


def test_evasive_route_is_seeded_and_query_order_free() -> None:
    sc = evasive(load_scenario("urban2"))
    b = TargetRoute(sc, np.random.default_rng(9))
    late = b.state_at(250.0)
    early = b.state_at(40.0)
    pa, _ = sample(TargetRoute(sc, np.random.default_rng(9)), 250.0, 1.0)
    assert_identical([early[0], late[0]], [pa[40], pa[250]], what="the route sampled in time order")
    other, _ = sample(TargetRoute(sc, np.random.default_rng(10)), 250.0, 1.0)
    assert_differ(pa, other, not_even_close=True)


def test_evasive_keys_parse_validate_and_round_trip() -> None:
    sc = generate_family("evasive", 3)
    text = scenario_to_toml(sc)
    assert 'behaviour = "evasive"' in text and "uturn_probability = 0.3" in text
    assert parse_scenario(text).target == sc.target
    assert "behaviour" not in scenario_to_toml(load_scenario("urban1"))  # steady files unchanged
    bad_values = ({"behaviour": '"zigzag"'}, {"stop_probability": "1.5"}, {"stop_s": "0.0"},
                  {"speed_min_mps": "30.0", "speed_max_mps": "10.0"})
    for bad in bad_values:
        broken = text
        for key, value in bad.items():
            broken = re.sub(rf"^{key} = .*$", f"{key} = {value}", broken, count=1, flags=re.M)
        assert broken != text
        with pytest.raises(ScenarioError, match=rf"bad\.toml: key 'target\.{list(bad)[-1]}'"):
            parse_scenario(broken, source="bad.toml")


def test_components_are_what_the_route_search_can_reach() -> None:
    from sim_vehicle.free_ground import FreeGround
    from sim_vehicle.scenario import Area

    # Two open squares touching only at a corner: the search never cuts a corner, so they are
    # two components; a goal in the other one is never proposed.
    b = np.array([[0.0, 300.0, 300.0, 600.0, 50.0], [300.0, 0.0, 600.0, 300.0, 50.0]])
    g = FreeGround(Area(0.0, 0.0, 600.0, 600.0), b, 10.0)
    assert g.n_components == 2
    a, c = g.cell(np.array([100.0, 100.0])), g.cell(np.array([500.0, 500.0]))
    assert g.labels[a] != g.labels[c] and g.astar(a, c) is None
    assert g.astar(a, g.cell(np.array([200.0, 150.0]))) is not None
