"""GA and PSO update rules by hand (pure functions with fixed draws)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.optimizers.ga import binary_tournament, polynomial_mutation, sbx_crossover
from gcs_planner.optimizers.pso import pso_move, pso_velocity


def test_pso_velocity_by_hand() -> None:
    v = np.array([[0.1, -0.2]])
    x = np.array([[0.0, 1.0]])
    pb = np.array([[1.0, 1.0]])
    gb = np.array([2.0, 0.0])
    r1 = np.array([[0.5, 0.25]])
    r2 = np.array([[0.1, 1.0]])
    out = pso_velocity(v, x, pb, gb, 0.7298, 1.49618, 1.49618, r1, r2)
    # 0.7298*0.1 + 1.49618*0.5*1 + 1.49618*0.1*2 ; 0.7298*-0.2 + 0 + 1.49618*1*(-1)
    exp = [0.07298 + 0.74809 + 0.299236, -0.14596 - 1.49618]
    assert out[0] == pytest.approx(exp)


def test_pso_move_clamps_velocity_clips_position_and_zeroes_velocity_at_bounds() -> None:
    lower, upper, vmax = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0]), np.array([0.4, 0.4, 0.4])
    x = np.array([[0.9, 0.0, -0.5]])
    v = np.array([[0.3, 1.0, -0.2]])
    x2, v2 = pso_move(x, v, lower, upper, vmax)
    assert x2[0] == pytest.approx([1.0, 0.4, -0.7])  # 0.9+0.3 clipped; v 1.0 clamped to 0.4
    assert v2[0] == pytest.approx([0.0, 0.4, -0.2])  # zeroed where the bound was hit


def test_sbx_by_hand() -> None:
    p1, p2 = np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 2.0, 3.0]])
    cross = np.array([[True, True, False]])
    u = np.array([[0.5, 0.75, 0.9]])
    c1, c2 = sbx_crossover(p1, p2, u, cross, eta=1.0)
    # u = 0.5 -> beta = 1 -> children = parents; u = 0.75 -> beta = (1/0.5)^(1/2) = sqrt(2);
    # the third variable is not crossed.
    b = np.sqrt(2.0)
    assert c1[0] == pytest.approx([0.0, 0.5 * (1 - b) * 2.0, 1.0])
    assert c2[0] == pytest.approx([1.0, 0.5 * (1 + b) * 2.0, 3.0])
    assert np.allclose(c1 + c2, p1 + p2)  # SBX keeps the parents' mean


def test_polynomial_mutation_by_hand_and_within_bounds() -> None:
    lower, upper = np.array([0.0, 0.0]), np.array([1.0, 1.0])
    x = np.array([[0.5, 0.5]])
    # u = 0.5: dq = (1 + 0)^p - 1 = 0 -> unchanged; mutate False -> unchanged.
    assert polynomial_mutation(x, lower, upper, np.array([[0.5, 0.1]]), np.array([[True, False]]), 20.0)[0] == pytest.approx([0.5, 0.5])
    # eta = 0 (p = 1), u = 0.25, x = 0.5: val = 0.5 + 0.5 * 0.5 = 0.75 -> dq = -0.25.
    y = polynomial_mutation(x, lower, upper, np.array([[0.25, 0.75]]), np.array([[True, True]]), 0.0)
    assert y[0] == pytest.approx([0.25, 0.75])
    rng = np.random.default_rng(0)
    X = rng.random((500, 2))
    Y = polynomial_mutation(X, lower, upper, rng.random((500, 2)), np.ones((500, 2), bool), 20.0)
    assert np.all(Y >= 0.0) and np.all(Y <= 1.0) and not np.allclose(X, Y)


def test_binary_tournament_lower_cost_wins_ties_to_first() -> None:
    f = np.array([3.0, 1.0, 2.0, 1.0])
    win = binary_tournament(f, np.array([0, 2, 1]), np.array([1, 0, 3]))
    assert list(win) == [1, 2, 1]
