"""Target estimator: CA Kalman filter (and IMM) on the interleaved state [x, y, vx, vy, ax, ay]."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_planner.tracking.estimator import (
    EstimatorConfig,
    TargetEstimator,
    ca_process_noise,
    ca_transition,
)
from tests.helpers.planner import fix


def _straight_track(est, rng, steps, v=(15.0, 0.0), p0=(100.0, 200.0), sigma=5.0, t0=0.0):
    v = np.asarray(v)
    for k in range(steps):
        t = t0 + k
        truth = np.asarray(p0) + v * t
        est.update([fix(t, truth + rng.normal(0, sigma, 2), h_acc=sigma)], t)
    return np.asarray(p0) + v * (t0 + steps - 1)


def test_matrices_are_interleaved_per_axis():
    F = ca_transition(2.0)
    assert F[0, 2] == 2.0 and F[0, 4] == 2.0 and F[2, 4] == 2.0 and F[0, 1] == 0.0
    Q = ca_process_noise(1.0, 2.0)
    # x couples with vx (index 2) and ax (4), never with y (1): Wiener-acceleration blocks.
    assert Q[0, 0] == pytest.approx(4.0 / 4) and Q[0, 2] == pytest.approx(4.0 / 2)
    assert Q[0, 1] == 0.0 and Q[1, 3] == pytest.approx(4.0 / 2) and Q[4, 4] == pytest.approx(4.0)


@pytest.mark.parametrize("model", ["ca", "imm"])
def test_converges_on_constant_velocity_track(model):
    rng = np.random.default_rng(1)
    est = TargetEstimator(EstimatorConfig(model=model, sigma_a_mps2=0.2))
    truth = _straight_track(est, rng, 40)
    assert np.hypot(*(est.x[:2] - truth)) < 5.0
    assert np.hypot(*(est.x[2:4] - [15.0, 0.0])) < 1.5
    assert est.n_fixes == 40


def test_predicts_through_a_gap_with_growing_covariance():
    rng = np.random.default_rng(2)
    est = TargetEstimator(EstimatorConfig(model="ca", sigma_a_mps2=0.2))
    _straight_track(est, rng, 30)
    traces = [np.trace(est.P[:2, :2])]
    for k in range(1, 6):
        est.update([], 29.0 + k)
        traces.append(np.trace(est.P[:2, :2]))
    assert all(b > a for a, b in zip(traces, traces[1:]))
    err = np.hypot(*(est.x[:2] - [100 + 15 * 34, 200]))
    assert err < 3.0 * math.sqrt(traces[-1]) and err < 30.0  # consistent with its covariance
    # [ours] after a gap of >= 3 steps the mean acceleration is zero.
    assert est.gap_steps(34.0) >= 3 and np.all(est.x[4:6] == 0.0)


@pytest.mark.parametrize("model", ["ca", "imm"])
def test_two_simultaneous_fixes_shrink_covariance_more_than_one(model):
    rng = np.random.default_rng(3)
    one, two = TargetEstimator(EstimatorConfig(model=model)), TargetEstimator(EstimatorConfig(model=model))
    for k in range(10):
        z1, z2 = rng.normal(0, 5, 2), rng.normal(0, 5, 2)
        one.update([fix(k, z1)], k)
        two.update([fix(k, z1, sysid=1), fix(k, z2, sysid=2)], k)
    assert np.trace(two.P[:2, :2]) < 0.75 * np.trace(one.P[:2, :2])


@pytest.mark.parametrize("model", ["ca", "imm"])
def test_h_acc_sets_measurement_noise(model):
    a, b = TargetEstimator(EstimatorConfig(model=model)), TargetEstimator(EstimatorConfig(model=model))
    for k in range(5):
        a.update([fix(k, [0, 0], h_acc=2.0)], k)
        b.update([fix(k, [0, 0], h_acc=20.0)], k)
    assert np.trace(a.P[:2, :2]) < np.trace(b.P[:2, :2])


@pytest.mark.parametrize("model", ["ca", "imm"])
def test_horizon_shapes_growth_and_speed_clip(model):
    rng = np.random.default_rng(4)
    est = TargetEstimator(EstimatorConfig(model=model, nominal_speed_mps=15.0, max_speed_factor=1.5))
    _straight_track(est, rng, 20)
    xs, Ps = est.horizon(5, 1.0)
    assert xs.shape == (5, 6) and Ps.shape == (5, 6, 6)
    tr = [np.trace(P[:2, :2]) for P in Ps]
    assert all(b > a for a, b in zip(tr, tr[1:]))
    assert xs[4, 0] == pytest.approx(est.x[0] + 5 * 15.0, abs=8.0)
    # A track at 40 m/s is clipped to 1.5 x 15 = 22.5 m/s in the forecast and the filter.
    fast = TargetEstimator(EstimatorConfig(model=model))
    _straight_track(fast, rng, 20, v=(40.0, 0.0), sigma=1.0)
    xs, _ = fast.horizon(5, 1.0)
    assert np.all(np.hypot(xs[:, 2], xs[:, 3]) <= 22.5 + 1e-9)


def test_velocity_fusion_speeds_up_convergence():
    rng = np.random.default_rng(6)
    errs = []
    for use in (False, True):
        est = TargetEstimator(EstimatorConfig(model="ca", use_fix_velocity=use))
        for k in range(6):
            truth = np.array([15.0 * k, 0.0])
            est.update([fix(k, truth + rng.normal(0, 5, 2), vel=[15.0, 0.0] + rng.normal(0, 1, 2))], k)
        errs.append(np.hypot(*(est.x[2:4] - [15.0, 0.0])))
    assert errs[1] < errs[0] and errs[1] < 1.5


def test_malformed_fix_is_rejected_and_counted():
    est = TargetEstimator()
    est.update([fix(0.0, [math.nan, 1.0]), fix(0.0, [5.0, 5.0])], 0.0)
    assert est.n_rejected == 1 and est.n_fixes == 1
    assert np.allclose(est.x[:2], [5.0, 5.0])


def test_uninitialised_has_no_state():
    est = TargetEstimator()
    est.update([], 3.0)
    assert not est.initialised
    with pytest.raises(RuntimeError):
        est.horizon(5, 1.0)


def test_imm_mode_probabilities_are_reported():
    rng = np.random.default_rng(5)
    est = TargetEstimator(EstimatorConfig(model="imm"))
    _straight_track(est, rng, 30)
    mu = est.mode_probabilities
    assert mu is not None and mu.sum() == pytest.approx(1.0) and mu[0] > 0.5  # straight -> CV mode
    xs, Ps = est.horizon(5, 1.0)
    assert xs.shape == (5, 6) and np.all(np.linalg.eigvalsh(Ps[:, :2, :2]) > 0)


@pytest.mark.parametrize("model", ["ca", "imm"])
def test_same_instant_fixes_give_the_same_bits_in_any_arrival_order(model):
    # Live, the fixes of one instant arrive over several links in whatever order the sockets
    # are served; the estimate must not depend on it (lockstep runs repeat bit for bit).
    rng = np.random.default_rng(5)
    a, b = TargetEstimator(EstimatorConfig(model=model)), TargetEstimator(EstimatorConfig(model=model))
    for k in range(8):
        group = [fix(k, np.array([100.0 + 15.0 * k, 200.0]) + rng.normal(0, 5, 2),
                     vel=np.array([15.0, 0.0]) + rng.normal(0, 1, 2), h_acc=4.0 + s, sysid=s)
                 for s in (1, 2, 3)]
        a.update(group, k)
        b.update([group[2], group[0], group[1]], k)
        assert np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P), f"differ after step {k}"
