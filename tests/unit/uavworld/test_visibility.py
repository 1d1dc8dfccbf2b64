"""Camera visibility on hand-built geometry: footprint cone and building occlusion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicle.scenario import load_scenario
from uavworld.visibility import TARGET_HEIGHT_M, in_footprint, line_of_sight_clear, visible

NO_BUILDINGS = np.zeros((0, 5))
TAN45 = math.tan(math.radians(45.0))


def box(x0: float, y0: float, x1: float, y1: float, h: float) -> np.ndarray:
    return np.array([[x0, y0, x1, y1, h]], dtype=np.float64)


def vis(uav: tuple[float, float, float], target: tuple[float, float], buildings: np.ndarray,
        tan_fov: float = TAN45) -> bool:
    out = visible(np.array(uav, dtype=float), np.array(target, dtype=float), buildings, tan_fov)
    assert out.shape == ()
    return bool(out)


# ------------------------------------------------------------------ footprint


def test_footprint_boundary_is_altitude_times_tan_fov() -> None:
    # tan = 0.5 and h = 200 m -> radius exactly 100 m; (60, 80) lies exactly on the circle.
    assert bool(in_footprint([0.0, 0.0], 200.0, [60.0, 80.0], 0.5))
    assert not bool(in_footprint([0.0, 0.0], 200.0, [60.0, 80.001], 0.5))
    assert vis((10.0, 20.0, 200.0), (70.0, 100.0), NO_BUILDINGS, 0.5)
    assert not vis((10.0, 20.0, 200.0), (70.0, 100.01), NO_BUILDINGS, 0.5)
    # At 45 deg the radius equals the altitude, and it scales with altitude.
    r = 200.0 * TAN45
    assert vis((0.0, 0.0, 200.0), (r * (1 - 1e-9), 0.0), NO_BUILDINGS)
    assert not vis((0.0, 0.0, 200.0), (r * (1 + 1e-9), 0.0), NO_BUILDINGS)
    assert vis((0.0, 0.0, 300.0), (250.0, 0.0), NO_BUILDINGS)
    assert not vis((0.0, 0.0, 200.0), (0.0, -250.0), NO_BUILDINGS)


def test_directly_below_is_visible() -> None:
    assert vis((500.0, 500.0, 200.0), (500.0, 500.0), NO_BUILDINGS)


# ------------------------------------------------------------------ occlusion

WALL = box(100.0, -20.0, 140.0, 20.0, 60.0)


def test_behind_a_building_is_hidden_in_front_is_visible() -> None:
    uav = (0.0, 0.0, 200.0)
    assert not vis(uav, (160.0, 0.0), WALL)  # ray is at ~13 m at the far wall: blocked
    assert vis(uav, (60.0, 0.0), WALL)  # same bearing, in front of the building
    assert vis(uav, (160.0, 80.0), WALL)  # beside it (ray passes north of the box)
    # A UAV on the other side sees the same target.
    assert vis((200.0, 0.0, 200.0), (160.0, 0.0), WALL)


def test_line_of_sight_along_a_wall_plane() -> None:
    # Segment in the plane x = 100 (the west wall), passing the wall face below the roof.
    s = np.array([100.0, -100.0, 200.0])
    t = np.array([100.0, 30.0, TARGET_HEIGHT_M])  # below 60 m from y = -8.8 m on
    assert not bool(line_of_sight_clear(s, t, WALL))  # closed box: grazing the face blocks
    # The same segment 1 cm west of the wall (parallel, outside the slab) is clear.
    assert bool(line_of_sight_clear(s - [0.01, 0, 0], t - [0.01, 0, 0], WALL))
    # In the wall plane but entirely above the roof: clear.
    assert bool(line_of_sight_clear([100.0, -100.0, 200.0], [100.0, 30.0, 61.0], WALL))
    # Along the wall direction but over the building's ground strip and through it: blocked.
    assert not bool(line_of_sight_clear([120.0, -100.0, 30.0], [120.0, 100.0, 30.0], WALL))


def test_roof_edge_just_clearing_vs_just_touching() -> None:
    # Ray from (0, 0, 200.5) to the target at (100, 0, 0.5) descends 2 m per metre east:
    # it is at exactly 100.5 m over the building's far roof edge at x = 50.
    uav = (0.0, 0.0, 200.0 + TARGET_HEIGHT_M)
    target = (100.0, 0.0)
    touching = box(40.0, -10.0, 50.0, 10.0, 100.5)
    clearing = box(40.0, -10.0, 50.0, 10.0, 100.4)
    assert not vis(uav, target, touching)  # closed box: touching the edge blocks
    assert vis(uav, target, clearing)
    assert not vis(uav, target, box(40.0, -10.0, 50.0, 10.0, 100.6))
    # A UAV right above a roof looking at a target just beside the building: blocked.
    assert not vis((45.0, 0.0, 200.0), (45.0, 15.0), touching)


def test_target_at_the_foot_of_a_wall() -> None:
    foot = (100.0, 0.0)  # exactly on the west face of WALL, at ground level
    assert vis((0.0, 0.0, 200.0), foot, WALL)  # seen from the west (the visible side)
    assert vis((100.0, 0.0, 200.0), (99.9, 0.0), WALL)  # straight down, just west of it
    # Seen from the east the ray crosses the building: hidden.
    assert not vis((240.0, 0.0, 200.0), foot, WALL)


def test_no_buildings_means_footprint_only() -> None:
    rng = np.random.default_rng(0)
    uav = np.column_stack([rng.uniform(0, 400, 200), rng.uniform(0, 400, 200), np.full(200, 200.0)])
    tgt = rng.uniform(0, 400, (200, 2))
    assert np.array_equal(visible(uav, tgt, NO_BUILDINGS, TAN45), in_footprint(uav[:, :2], uav[:, 2], tgt, TAN45))
    assert line_of_sight_clear(uav, np.column_stack([tgt, np.zeros(200)]), NO_BUILDINGS).all()


def test_broadcast_over_population_uav_horizon_equals_a_loop() -> None:
    sc = load_scenario("urban1")
    b = sc.buildings
    rng = np.random.default_rng(42)
    P, N, L = 3, 4, 5
    tgt = rng.uniform(300, 1200, (L, 2))
    # UAVs scattered around the target points so that in-cone, occluded and clear all occur.
    uav = np.empty((P, N, L, 3))
    uav[..., :2] = tgt + rng.uniform(-260, 260, (P, N, L, 2))
    uav[..., 2] = rng.choice([150.0, 200.0], (P, N, L))
    got = visible(uav, tgt, b, sc.sensor.tan_fov)
    assert got.shape == (P, N, L)
    expect = np.zeros((P, N, L), dtype=bool)
    for p, n, k in np.ndindex(P, N, L):
        expect[p, n, k] = bool(visible(uav[p, n, k], tgt[k], b, sc.sensor.tan_fov))
    assert np.array_equal(got, expect)
    cone = in_footprint(uav[..., :2], uav[..., 2], tgt, sc.sensor.tan_fov)
    assert got.any() and (cone & ~got).any() and (~cone).any()  # all three cases exercised
    # The occlusion test alone broadcasts too.
    t3 = np.concatenate([tgt, np.full((L, 1), TARGET_HEIGHT_M)], axis=-1)
    los = line_of_sight_clear(uav, t3, b)
    assert los.shape == (P, N, L)
    for p, n, k in np.ndindex(P, N, L):
        assert bool(los[p, n, k]) == bool(line_of_sight_clear(uav[p, n, k], t3[k], b))
    assert np.array_equal(got, cone & los)


@pytest.mark.parametrize("height", [20.0, 100.0])
def test_taller_building_occludes_more(height: float) -> None:
    # A 20 m building 40 m in front of the target hides it only from a low grazing ray.
    b = box(100.0, -20.0, 140.0, 20.0, height)
    target = (150.0, 0.0)
    expect_visible_high = height < 25.0
    assert vis((0.0, 0.0, 200.0), target, b) is False  # ray at x=140: z ~ 13.8 m < 20 m
    assert vis((150.0, 190.0, 200.0), target, b) is True  # from the north, not over the box
    assert vis((-10.0, 0.0, 1000.0), target, b, tan_fov=1.0) is expect_visible_high


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    sx=st.floats(-300, 300), sy=st.floats(-300, 300), sz=st.floats(20, 250),
    fx=st.floats(-1.0, 2.0), fy=st.floats(-1.0, 2.0),
    bx=st.floats(-150, 100), by=st.floats(-150, 100), w=st.floats(5, 120), d=st.floats(5, 120),
    h=st.floats(5, 150),
)
def test_slab_test_agrees_with_dense_sampling(sx, sy, sz, fx, fy, bx, by, w, d, h) -> None:
    """Oracle: a segment with a sample deep inside the box is blocked; one that never comes
    within 0.5 m of it is clear (grazing cases in between are left to the hand-built tests).
    The target is drawn around the box (fractions of its size) so that crossings are common."""
    s = np.array([sx, sy, sz])
    t = np.array([bx + fx * w, by + fy * d, TARGET_HEIGHT_M])
    b = box(bx, by, bx + w, by + d, h)
    pts = s + np.linspace(0.0, 1.0, 20001)[:, None] * (t - s)  # <= 0.05 m apart
    lo = np.array([bx, by, 0.0])
    hi = np.array([bx + w, by + d, h])
    deep = np.all((pts > lo + 0.5) & (pts < hi - 0.5), axis=1).any()
    near = np.all((pts >= lo - 0.5) & (pts <= hi + 0.5), axis=1).any()
    clear = bool(line_of_sight_clear(s, t, b))
    if deep:
        assert not clear
    if not near:
        assert clear
