"""Loiter circles kept apart: the one push, the fallback's apart, the fleet's own start loiters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavworld.loiters import (
    Airframe,
    apart,
    approach_separation,
    loiter_conflicts,
    push_from,
    start_loiter_centres,
)

R, MARGIN = 150.0, 50.0
NEED = 2 * R + MARGIN


def test_push_from_moves_only_a_point_too_close() -> None:
    assert push_from((10.0, 0.0), (0.0, 0.0), 5.0) == (10.0, 0.0)
    assert push_from((3.0, 4.0), (0.0, 0.0), 10.0) == pytest.approx((6.0, 8.0))
    assert push_from((1.0, 1.0), (1.0, 1.0), 2.0) == pytest.approx((3.0, 1.0))  # coincident: due east


def test_apart_is_the_fallbacks_helper() -> None:
    from gcs_planner.link.fallback import apart as fallback_apart

    assert fallback_apart is apart  # one implementation, imported by the ground station
    p = apart((100.0, 0.0), 0.0, [(0.0, 0.0, 0.0)], R, MARGIN)
    assert p == pytest.approx((NEED, 0.0))
    assert apart((100.0, 0.0), 0.0, [(0.0, 0.0, 60.0)], R, MARGIN) == (100.0, 0.0)  # another layer


@pytest.mark.parametrize("radius", [R, -R])
def test_a_free_vehicle_starts_on_its_tangent_circle(radius: float) -> None:
    # Heading north at (1000, 1000): clockwise circles to the east of it, counter-clockwise to the west.
    (c,) = start_loiter_centres([1000.0], [1000.0], [0.0], radius, MARGIN)
    assert c == pytest.approx((1000.0 + math.copysign(R, radius), 1000.0))
    (c,) = start_loiter_centres([0.0], [0.0], [math.pi / 2], R, MARGIN)  # heading east: centre to the south
    assert c == pytest.approx((0.0, -R))


def _close_fleet() -> tuple[list[float], list[float], list[float]]:
    """Five vehicles in a row 100 m apart, all heading north, and one on top of another."""
    east = [500.0, 600.0, 700.0, 800.0, 900.0, 700.0]
    north = [700.0] * 5 + [700.0]
    yaw = [0.0] * 5 + [0.0]
    return east, north, yaw


def test_a_fleet_started_close_together_gets_circles_apart_clear_of_the_starts_and_inside() -> None:
    east, north, yaw = _close_fleet()
    starts = list(zip(east, north, strict=True))
    assert len(loiter_conflicts(start_loiter_centres(east, north, yaw, R, MARGIN, iterations=0), R, MARGIN)) > 0
    bounds = (0.0, 0.0, 1500.0, 1500.0)
    c = start_loiter_centres(east, north, yaw, R, MARGIN, bounds)
    assert loiter_conflicts(c, R, MARGIN) == []
    for i, ci in enumerate(c):
        for j, cj in enumerate(c):
            if i != j:
                assert math.dist(ci, cj) >= NEED - 1e-3
                assert math.dist(ci, starts[j]) >= R + MARGIN / 2 - 1e-3  # no one starts near another's circle
        assert R <= ci[0] <= 1500 - R and R <= ci[1] <= 1500 - R
    assert start_loiter_centres(east, north, yaw, R, MARGIN, bounds) == c  # deterministic


def test_a_fleet_too_big_for_its_map_is_reported_not_hidden() -> None:
    east, north, yaw = _close_fleet()
    c = start_loiter_centres(east, north, yaw, R, MARGIN, (0.0, 0.0, 700.0, 700.0))
    assert len(loiter_conflicts(c, R, MARGIN)) > 0
    assert all(np.isfinite(c).ravel())


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="one entry per vehicle"):
        start_loiter_centres([0.0, 1.0], [0.0], [0.0], R, MARGIN)
    with pytest.raises(ValueError, match="finite"):
        start_loiter_centres([0.0], [0.0], [0.0], math.nan, MARGIN)


def test_with_the_airframe_the_approach_flights_are_checked_and_keep_apart() -> None:
    # Five abreast, 100 m apart, heading north: the first placement's approaches meet (21 m).
    east, north, yaw = [550.0, 650.0, 750.0, 850.0, 950.0], [700.0] * 5, [0.0] * 5
    starts = list(zip(east, north, strict=True))
    frame = Airframe(30.0, math.radians(45.0), 0.25, math.radians(90.0))
    bounds = (0.0, 0.0, 1500.0, 1500.0)
    first = start_loiter_centres(east, north, yaw, R, MARGIN, bounds)
    checked = start_loiter_centres(east, north, yaw, R, MARGIN, bounds, frame)
    assert loiter_conflicts(checked, R, MARGIN) == []
    sep_first = approach_separation(starts, yaw, first, R, frame)
    sep_checked = approach_separation(starts, yaw, checked, R, frame)
    assert sep_checked > sep_first + 10.0 and sep_checked > 40.0
    # A fleet whose tangent circles are free is not checked, nor moved.
    assert start_loiter_centres([0.0, 2000.0], [0.0, 0.0], [0.0, 0.0], R, MARGIN, None, frame) == [(R, 0.0),
                                                                                                   (2000.0 + R, 0.0)]


def test_the_approach_check_measures_the_closest_approach() -> None:
    frame = Airframe(30.0, math.radians(45.0), 0.25, math.radians(90.0))
    # Two on their tangent circles, centres 700 m apart, flown in mirror image: half a lap on they
    # are both on the line between the centres, 1000 - 4 R apart, the closest they come.
    sep = approach_separation([(0.0, 0.0), (1000.0, 0.0)], [0.0, math.pi], [(R, 0.0), (1000.0 - R, 0.0)], R, frame,
                              horizon_s=60.0)
    assert sep == pytest.approx(1000.0 - 4 * R, abs=2.0)
