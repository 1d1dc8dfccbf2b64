"""The belief's support on narrow streets: sub-sampled cells where the centre test misses streets."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gcs_planner.planning.search.belief import TargetBelief
from uavworld.map import BUILTIN_SCENARIOS, load_map


def _belief(city, margin: float = 5.0) -> TargetBelief:
    return TargetBelief(city, cell_m=20.0, street_margin_m=margin, speed_mps=15.0, p_miss=0.2)


def _grid(street_m: float, block_m: float = 60.0, size: float = 1500.0) -> np.ndarray:
    """Square blocks of ``block_m`` with streets of ``street_m`` between them, offset off the cell lattice."""
    pitch = block_m + street_m
    starts = np.arange(street_m + 3.0, size - block_m, pitch)
    return np.array([[x, y, x + block_m, y + block_m, 40.0] for x in starts for y in starts])


def _street_points(street_m: float, block_m: float = 60.0, size: float = 1500.0) -> np.ndarray:
    """Points on the centre lines of the streets between the blocks of :func:`_grid`."""
    pitch = block_m + street_m
    lines = np.arange(street_m + 3.0, size - block_m, pitch) + block_m + 0.5 * street_m
    along = np.arange(100.0, size - 100.0, 7.0)
    a, b = np.meshgrid(lines[:-1], along, indexing="ij")
    return np.vstack([np.column_stack([a.ravel(), b.ravel()]), np.column_stack([b.ravel(), a.ravel()])])


@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_maps_whose_centre_grid_has_every_street_keep_it(name: str) -> None:
    b = _belief(load_map(name))
    assert b.subsampled == (name == "oldtown")
    if not b.subsampled:
        X, Y = np.meshgrid(b.xs, b.ys, indexing="ij")
        np.testing.assert_array_equal(b.cells_xy, np.column_stack([X[b.support], Y[b.support]]))


def test_streets_twice_the_margin_plus_5_m_wide_are_all_support() -> None:
    margin = 5.0
    street = 2 * margin + 5.0  # 15 m: a 5 m free band that 20 m cell centres mostly miss
    city = dataclasses.replace(load_map("urban1"), buildings=_grid(street))
    b = _belief(city, margin)
    assert b.subsampled
    labels_free = b.support.sum()
    assert labels_free > 0.9 * b.cells_xy.shape[0]  # one component (the support is the largest)
    # Every street point has a support cell of its own (its cell is support).
    pts = _street_points(street)
    i = np.floor((pts[:, 0] - city.area.x_min) / b.cell_m).astype(int)
    j = np.floor((pts[:, 1] - city.area.y_min) / b.cell_m).astype(int)
    assert b.support[i, j].all()
    # A support cell's point is free ground, clear of every building grown by the margin.
    bx = city.buildings
    inside = ((b.cells_xy[:, None, 0] >= bx[None, :, 0] - margin) & (b.cells_xy[:, None, 0] <= bx[None, :, 2] + margin)
              & (b.cells_xy[:, None, 1] >= bx[None, :, 1] - margin) & (b.cells_xy[:, None, 1] <= bx[None, :, 3] + margin))
    assert not inside.any()
    # The centre test alone would have missed most of those streets.
    X, Y = np.meshgrid(b.xs, b.ys, indexing="ij")
    centre_free = np.ones(X.shape, dtype=bool)
    for x0, y0, x1, y1, _h in bx:
        centre_free &= ~((X >= x0 - margin) & (X <= x1 + margin) & (Y >= y0 - margin) & (Y <= y1 + margin))
    assert centre_free[i, j].mean() < 0.8


def test_a_map_without_free_ground_is_refused() -> None:
    # Four blocks with 8 m gaps between them and covering the rim: with a 5 m margin nothing is free.
    boxes = [[-10, -10, 746, 746, 40], [754, -10, 1510, 746, 40], [-10, 754, 746, 1510, 40], [754, 754, 1510, 1510, 40]]
    city = dataclasses.replace(load_map("urban1"), buildings=np.array(boxes, dtype=float))
    with pytest.raises(ValueError, match="no free ground"):
        _belief(city)
