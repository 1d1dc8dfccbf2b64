"""Line-of-sight by azimuth sector: the same answers as the full box list, for every segment."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs_planner.planning.cost import CostConfig, HorizonProblem
from gcs_planner.planning.cost_cfunc import horizon_kernel
from gcs_planner.planning.los_kernel import (
    AZIMUTH_SECTORS,
    azimuth_bins_kernel,
    los_clear_binned_kernel,
    los_clear_kernel,
)
from sim_vehicle.scenario import load_scenario
from tests.helpers.determinism import assert_identical
from tests.helpers.planner import fleet
from uavworld.visibility import TARGET_HEIGHT_M, line_of_sight_clear


def _targets_and_segments(rng: np.random.Generator, b: np.ndarray, n_t: int, n_s: int):
    """Targets beside, between and on the corners of towers, and camera points all around them."""
    k = rng.integers(0, b.shape[0], n_t)
    side = rng.integers(0, 4, n_t)
    # a point just outside (or on) a face or a corner of a random building: the hard cases
    gap = rng.choice([0.0, 0.5, 1.5, 2.5, 10.0, 40.0], n_t)
    u = rng.uniform(0.0, 1.0, n_t)
    x = np.where(side == 0, b[k, 0] - gap, np.where(side == 1, b[k, 2] + gap, b[k, 0] + u * (b[k, 2] - b[k, 0])))
    y = np.where(side == 2, b[k, 1] - gap, np.where(side == 3, b[k, 3] + gap, b[k, 1] + u * (b[k, 3] - b[k, 1])))
    corner = rng.uniform(size=n_t) < 0.2
    x = np.where(corner, b[k, 2] + gap, x)
    y = np.where(corner, b[k, 3] + gap, y)
    T = np.column_stack([x, y])
    # camera points: any bearing, 0 to 600 m away (a few straight above), 20 to 300 m up
    d = rng.uniform(0.0, 600.0, (n_t, n_s))
    d[:, :3] = [0.0, 1e-7, 0.3]
    a = rng.uniform(-math.pi, math.pi, (n_t, n_s))
    a[:, 3:7] = [-math.pi, math.pi, 0.0, math.pi / 2]  # on sector boundaries
    S = np.stack([T[:, 0:1] + d * np.cos(a), T[:, 1:2] + d * np.sin(a), rng.uniform(20.0, 300.0, (n_t, n_s))], axis=-1)
    return T, S


@pytest.mark.parametrize("name", ["downtown", "oldtown", "urban1"])
def test_the_sector_lists_give_every_segment_the_full_lists_answer(name):
    rng = np.random.default_rng(5)
    b = load_scenario(name).buildings
    T, S = _targets_and_segments(rng, b, 60, 200)
    boxes = np.ascontiguousarray(np.broadcast_to(b, (T.shape[0], *b.shape)))
    nbox = np.full(T.shape[0], b.shape[0], dtype=np.int64)
    table = azimuth_bins_kernel(boxes, nbox, T, AZIMUTH_SECTORS)
    tz = TARGET_HEIGHT_M
    blocked = 0
    for j in range(T.shape[0]):
        full = [los_clear_kernel(*s, T[j, 0], T[j, 1], tz, b, b.shape[0]) for s in S[j]]
        binned = [los_clear_binned_kernel(*s, T[j, 0], T[j, 1], tz, b, table[j]) for s in S[j]]
        assert_identical(np.array(full), np.array(binned), what=f"sector lists of {name} target {j}")
        ref = line_of_sight_clear(S[j], np.array([T[j, 0], T[j, 1], tz]), b)
        assert_identical(ref, np.array(full), what="the full list against uavworld's slab test")
        blocked += len(full) - sum(full)
    assert blocked > 0.05 * S.shape[0] * S.shape[1]  # both outcomes are exercised
    # and the lists are short: what the sectors are for
    lengths = np.diff(table[:, 1: 2 + AZIMUTH_SECTORS], axis=1)
    assert lengths.mean() < 0.35 * b.shape[0]


def test_a_box_around_or_beside_the_target_is_in_every_sector_and_one_far_off_in_few():
    boxes = np.array([[[-5.0, -5.0, 5.0, 5.0, 50.0],  # the target is inside this footprint
                       [2.2, -1.0, 10.0, 1.0, 50.0],  # 2.2 m east: within AZIMUTH_ALL_M after the pad
                       [300.0, -10.0, 320.0, 10.0, 50.0]]])  # due east, far
    table = azimuth_bins_kernel(boxes, np.array([3], dtype=np.int64), np.zeros((1, 2)), 8)
    row = table[0]
    assert row[0] == 8
    members = [set(row[row[1 + s]: row[2 + s]].tolist()) for s in range(8)]
    assert all({0, 1} <= m for m in members)
    assert [s for s in range(8) if 2 in members[s]] == [3, 4]  # bearing 0 is the sectors' boundary


def _pointable_downtown(rng):
    sc = load_scenario("downtown")
    b = sc.buildings
    k = int(np.argmax(b[:, 4]))
    t0 = np.array([b[k, 2] + 12.0, 0.5 * (b[k, 1] + b[k, 3])])
    cfg = CostConfig()
    target = t0 + np.arange(1, 6 + cfg.terminal_hold_steps)[:, None] * np.array([0.0, 12.0])
    fl = fleet(t0[0] + rng.uniform(-400, 400, 3), t0[1] + rng.uniform(-400, 400, 3), rng.uniform(-3, 3, 3),
               roll=rng.uniform(-0.6, 0.6, 3), alt=200.0, tan_fov=math.tan(math.radians(20.0)))
    fl = dataclasses.replace(fl, pointable=np.ones(3), max_tilt=np.full(3, math.radians(60.0)),
                             max_range=np.full(3, 600.0))
    return HorizonProblem(fl, target, b, 1.0, cfg)


def test_the_cost_with_sector_lists_is_the_cost_without_them_bit_for_bit():
    rng = np.random.default_rng(8)
    p = _pointable_downtown(rng)
    assert p._bins.shape[1] > 0
    X = rng.uniform(p.lower, p.upper, (400, p.dim))
    with_bins = p.cost(X)
    p._bins = np.zeros((p._bins.shape[0], 0), dtype=np.int64)  # no sectors: the full lists
    assert_identical(with_bins, p.cost(X), what="the cost with and without azimuth sectors")
    # the compiled optimizers' cfunc reads the same table
    p2 = _pointable_downtown(np.random.default_rng(8))
    cf, args = horizon_kernel(p2)
    assert args[4].shape == p2._bins.shape and args[4].shape[1] > 0
