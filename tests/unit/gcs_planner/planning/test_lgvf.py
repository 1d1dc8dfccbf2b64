"""LGVF standoff-tracking baseline (Frew et al. 2008): field properties and closed-loop orbit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_planner.planning.lgvf import (
    LgvfConfig,
    LgvfPlanner,
    lgvf_desired_velocity,
    lgvf_field,
    phase_speeds,
)
from sim_vehicle.scenario import load_scenario
from tests.helpers.planner import fix, uav_obs
from uavworld.dynamics import dubins_step


def test_field_magnitude_is_v0_and_circulates_on_the_circle():
    rng = np.random.default_rng(0)
    rel = rng.uniform(-1000, 1000, (500, 2))
    f = lgvf_field(rel, 150.0, 30.0)
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 30.0, rtol=1e-12)
    ang = rng.uniform(0, 2 * np.pi, 50)
    on = 150.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    f = lgvf_field(on, 150.0, 30.0)
    np.testing.assert_allclose(f, 30.0 * np.column_stack([-on[:, 1], on[:, 0]]) / 150.0, atol=1e-9)
    # Far away the field points (almost) at the target; clockwise flips the circulation.
    far = lgvf_field(np.array([[5000.0, 0.0]]), 150.0, 30.0)
    assert far[0, 0] < -29.0
    cw = lgvf_field(on, 150.0, 30.0, clockwise=True)
    np.testing.assert_allclose(cw, -f, atol=1e-9)


def test_moving_target_correction_keeps_inertial_speed_v0():
    rng = np.random.default_rng(1)
    rel = rng.uniform(-600, 600, (200, 2))
    vt = np.array([10.0, -8.0])
    vd = lgvf_desired_velocity(rel, vt, 150.0, 30.0)
    np.testing.assert_allclose(np.linalg.norm(vd, axis=1), 30.0, rtol=1e-9)


def _orbit(planner, seconds, target=(700.0, 700.0)):
    obs = [uav_obs(1, 1100.0, 300.0, yaw=0.5)]
    e, n, psi, roll = 1100.0, 300.0, 0.5, 0.0
    radii = []
    for k in range(seconds):
        u = [uav_obs(1, e, n, yaw=psi, roll=roll)]
        d = planner.decide(float(k), u, [fix(k, target, vel=[0.0, 0.0], h_acc=1.0)])
        assert abs(d.roll_cmd[0]) <= math.radians(45.0) + 1e-12
        roll = float(d.roll_cmd[0])
        for _ in range(10):  # 0.1 s ZOH substeps inside the sample time
            e, n, psi = (float(v) for v in dubins_step(e, n, psi, roll, 30.0, 0.1))
        radii.append(math.hypot(e - target[0], n - target[1]))
    return np.array(radii), obs


def test_converges_to_standoff_circle_around_stationary_target():
    sc = load_scenario("urban1")
    planner = LgvfPlanner(sc, LgvfConfig(standoff_m=150.0))
    radii, _ = _orbit(planner, 150)
    tail = radii[90:]
    assert np.max(np.abs(tail - 150.0)) < 15.0
    assert abs(np.mean(tail) - 150.0) < 8.0


def test_decision_contract_and_phase_variant():
    sc = load_scenario("urban1")
    planner = LgvfPlanner(sc, LgvfConfig(variant="phase"))
    uavs = [uav_obs(1, 850.0, 700.0), uav_obs(2, 700.0, 850.0), uav_obs(3, 560.0, 700.0)]
    d = planner.decide(0.0, uavs, [fix(0.0, [700.0, 700.0], vel=[0.0, 0.0])])
    assert d.plan.shape == (3, 5) and d.predicted_paths.shape == (3, 5, 2)
    assert d.airspeed_cmd is not None and np.all((d.airspeed_cmd >= 24.0) & (d.airspeed_cmd <= 36.0))
    assert np.isnan(d.cost) and "J_s" in d.info
    fixed = LgvfPlanner(sc).decide(0.0, uavs, [fix(0.0, [700.0, 700.0])])
    assert fixed.airspeed_cmd is None


def test_phase_speeds_close_gaps():
    # Evenly spread on the circle: nominal speed (v0 r / r_d = v0); bunched: the leader speeds up.
    ang = np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    even = 150.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    np.testing.assert_allclose(phase_speeds(even, 30.0, 150.0, 0.1, (0.8, 1.2)), 30.0)
    ang = np.array([0.0, 0.2, 0.4])
    bunched = 150.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    v = phase_speeds(bunched, 30.0, 150.0, 0.1, (0.8, 1.2))
    assert v[2] == pytest.approx(36.0) and v[0] < v[2]


def test_standoff_follows_the_camera_footprint():
    from dataclasses import replace

    from gcs_planner.planning.lgvf import standoff_radius

    u1 = load_scenario("urban1")
    assert LgvfPlanner(u1).config.standoff_m == 150.0  # 0.75 x 200 m: the seed setup, unchanged
    narrow = load_scenario("narrow")  # 138 m footprint
    rd = LgvfPlanner(narrow).config.standoff_m
    assert rd == pytest.approx(0.75 * narrow.footprint_radius_m, abs=0.05) and rd < narrow.footprint_radius_m
    # A 120 m footprint: 0.75 R = 90 m is below 1.1 x the 91.7 m turn radius, which wins.
    tight = replace(narrow.map, sensor=replace(narrow.sensor, fov_half_angle_deg=30.96))
    assert tight.footprint_radius_m == pytest.approx(120.0, abs=0.1)
    assert standoff_radius(LgvfConfig(), tight) == pytest.approx(1.1 * 30.0 ** 2 / 9.80665, abs=0.05)
    # An explicit radius is flown as given, and the fraction is a setting.
    assert LgvfPlanner(narrow, LgvfConfig(standoff_m=150.0)).config.standoff_m == 150.0
    assert LgvfPlanner(u1, LgvfConfig(standoff_fraction=0.6)).config.standoff_m == 120.0
    with pytest.raises(ValueError):
        LgvfConfig(standoff_fraction=1.5)


def test_orbit_under_a_narrow_camera_keeps_the_target_in_the_footprint():
    narrow = load_scenario("narrow")
    planner = LgvfPlanner(narrow)
    radii, _ = _orbit(planner, 150)
    tail = radii[90:]
    rd = planner.config.standoff_m
    assert abs(np.mean(tail) - rd) < 8.0
    assert np.max(tail) < narrow.footprint_radius_m  # a fixed 150 m orbit would never see it
