"""The pointable gimbal in the in-process loop: the sensor switch, the decisions' aims, the world's gimbals."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs_planner.adapters.rerun_geometry import camera_frame_enu
from gcs_planner.planning.lgvf import LgvfConfig, standoff_radius
from gcs_planner.planning.methods import default_config, make_planner
from sim_vehicle.scenario import load_scenario, parse_scenario
from sim_vehicle.world import World
from tools.closed_loop import (
    apply_gimbal_commands,
    apply_roll_commands,
    camera_fixes,
    sample_ticks,
    step_sample,
    uav_observations,
)
from tools.closed_loop.run_spec import read_scenario_text
from tools.closed_loop.sensor_variant import with_sensor
from uavworld.camera import boresight, clamp_tilt, pointing_to
from uavworld.map import load_map


def test_the_pointable_variant_changes_the_sensor_only():
    name, text = read_scenario_text("urban1")
    assert with_sensor(text, "nadir", name) is text
    p = parse_scenario(with_sensor(text, "pointable", name), name)
    n = parse_scenario(text, name)
    assert p.sensor.pointable and p.sensor.fov_half_angle_deg == 20.0
    assert (p.sensor.noise_std_m, p.sensor.report_rate_hz) == (n.sensor.noise_std_m, n.sensor.report_rate_hz)
    np.testing.assert_array_equal(p.buildings, n.buildings)
    assert (p.target, p.uavs, p.wind, p.vehicle, p.area) == (n.target, n.uavs, n.wind, n.vehicle, n.area)
    again = with_sensor(with_sensor(text, "pointable", name), "pointable", name)
    assert parse_scenario(again, name).sensor == p.sensor
    with pytest.raises(ValueError):
        with_sensor(text, "fisheye", name)


@pytest.mark.parametrize("method", ["cro", "lgvf"])
def test_decisions_aim_the_gimbals_at_the_target_and_the_world_follows(method):
    sc = load_scenario("downtown-pointable")
    world = World(sc, seed=2)
    cfg = default_config(method, sc.map)
    # the fleet prior (an operator's setting): the scenario starts the target beside the fleet, so
    # the search's aims find it within the few decisions this test flies (the uniform prior sweeps
    # the whole map first)
    cfg = dataclasses.replace(cfg, search=dataclasses.replace(cfg.search, prior="fleet"))
    planner = make_planner(method, sc.map, np.random.default_rng(2),
                           dataclasses.replace(cfg, max_evals=300) if method == "cro" else cfg)
    ticks, per = sample_ticks(sc, world)
    pending, count = camera_fixes(world), 0
    tracked = 0
    for _ in range(12):
        uavs = uav_observations(world)
        assert all(u.pointable and u.max_range_m == sc.sensor.max_range_m for u in uavs)
        d = planner.decide(world.t_s, uavs, pending)
        assert d.gimbal_roi is not None and d.gimbal_roi.shape == (world.n, 3)
        apply_roll_commands(world, d, method)
        assert apply_gimbal_commands(world, d) == world.n
        if not d.info.get("search"):
            tracked += 1
            est = d.target_est
            np.testing.assert_allclose(d.gimbal_roi[:, :2], np.broadcast_to(est[:2] + 0.5 * est[2:4], (world.n, 2)))
        pending, count = step_sample(world, ticks, per, count)
    assert tracked >= 6
    # after a second of slewing each camera looks within a few degrees of the aim, as nearly as
    # its tilt limit allows (the aircraft moved meanwhile)
    P = world.positions
    look = boresight(world.pointing()[:, 0], world.pointing()[:, 1])
    want = boresight(*clamp_tilt(*pointing_to(P, d.gimbal_roi), sc.sensor.max_tilt_rad))
    ang = np.degrees(np.arccos(np.clip(np.sum(look * want, 1), -1.0, 1.0)))
    assert np.all(ang < 3.0)


def test_a_nadir_run_sends_no_gimbal_command():
    sc = load_scenario("downtown")
    world = World(sc, seed=0)
    d = make_planner("lgvf", sc.map, np.random.default_rng(0), None).decide(0.0, uav_observations(world),
                                                                          camera_fixes(world))
    assert d.gimbal_roi is None and apply_gimbal_commands(world, d) == 0


def test_lgvf_orbits_inside_the_pointed_reach_on_a_pointable_map():
    assert standoff_radius(LgvfConfig(), load_map("downtown")) == 150.0
    r = standoff_radius(LgvfConfig(), load_map("downtown-pointable"))
    assert 140.0 < r < 143.0  # 0.25 of the 566 m reach


def test_the_camera_frame_looks_along_the_boresight():
    for yaw, pitch in ((0.3, -0.5), (2.0, -math.pi / 2), (-1.0, -0.01)):
        M = camera_frame_enu(yaw, pitch)
        np.testing.assert_allclose(M.T @ M, np.eye(3), atol=1e-12)
        assert np.linalg.det(M) == pytest.approx(1.0)
        np.testing.assert_allclose(M[:, 2], boresight(yaw, pitch), atol=1e-12)
        assert M[2, 0] == 0.0  # the image's right is horizontal
        top = -M[:, 1]  # the image's top points along the heading
        assert top[0] * math.sin(yaw) + top[1] * math.cos(yaw) > 0.0
