"""The search with a pointable gimbal (issue 17): the aim, the cone it clears, the view table's reach."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from gcs_planner.contract import UavObs
from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.search.belief import TargetBelief, ViewTable, map_reach_m
from uavworld.camera import clamp_tilt, in_cone, pointable_reach_m, pointing_to
from uavworld.map import load_map
from uavworld.visibility import TARGET_HEIGHT_M, line_of_sight_clear


def _pointable_city(name="downtown"):
    city = load_map(name)
    return dataclasses.replace(city, sensor=dataclasses.replace(city.sensor, gimbal="pointable",
                                                                fov_half_angle_deg=20.0))


def _fleet(city, pts, pointable=True, camera=True):
    v, s = city.vehicle, city.sensor
    return FleetState.from_obs([
        UavObs(i + 1, float(x), float(y), v.altitude_m, 0.0, 0.0, v.airspeed_mps, math.radians(v.roll_limit_deg),
               s.tan_fov, pointable=pointable, max_tilt_rad=s.max_tilt_rad, max_range_m=s.max_range_m,
               has_camera=camera)
        for i, (x, y) in enumerate(pts)])


def _belief(city):
    return TargetBelief(city, cell_m=20.0, street_margin_m=5.0, speed_mps=15.0, p_miss=0.2)


def test_a_pointable_camera_aims_at_the_richest_cell_it_can_see_and_clears_its_cone():
    city = _pointable_city()
    b = _belief(city)
    c = city.area.center
    fl = _fleet(city, [c])
    rng = np.random.default_rng(3)
    b.p[b.support] = rng.uniform(0.0, 1.0, int(b.support.sum()))
    b.p /= b.p.sum()
    view = b.in_view(fl)
    aim = b.last_aims[0]
    assert np.all(np.isfinite(aim))
    uav = np.array([c[0], c[1], city.vehicle.altitude_m])
    reach = fl.reach_m[0]
    assert math.hypot(aim[0] - c[0], aim[1] - c[1]) <= reach
    assert line_of_sight_clear(uav, aim, b.buildings)
    # no visible cell in reach is richer than the aim (among the candidates it looked at)
    near = np.hypot(b.cells_xy[:, 0] - c[0], b.cells_xy[:, 1] - c[1]) <= reach
    tgt = np.column_stack([b.cells_xy, np.full(len(b.cells_xy), TARGET_HEIGHT_M)])
    seeable = near & line_of_sight_clear(np.broadcast_to(uav, tgt.shape), tgt, b.buildings)
    p_sup = b.p[b.support]
    k = int(np.argmin(np.hypot(b.cells_xy[:, 0] - aim[0], b.cells_xy[:, 1] - aim[1])))
    assert p_sup[k] == p_sup[seeable].max()
    # what it clears is the cone about the aim (clamped), with a clear line of sight
    yaw, pitch = clamp_tilt(*pointing_to(uav, aim), city.sensor.max_tilt_rad)
    cone = in_cone(uav, yaw, pitch, tgt, city.sensor.half_angle_rad, city.sensor.max_range_m)
    clear = line_of_sight_clear(np.broadcast_to(uav, tgt.shape), tgt, b.buildings)
    np.testing.assert_array_equal(view[b.support], cone & clear)
    assert 0 < view.sum() < seeable.sum()  # a cone, not the whole reach


def test_cameras_aim_at_different_cells_and_a_blind_vehicle_sees_nothing():
    city = _pointable_city()
    b = _belief(city)
    c = np.asarray(city.area.center)
    b.in_view(_fleet(city, [c, c + [60.0, 0.0]]))
    a = b.last_aims
    assert np.all(np.isfinite(a)) and np.hypot(*(a[0, :2] - a[1, :2])) > 0.0
    assert not b.in_view(_fleet(city, [c], camera=False)).any()
    assert np.all(np.isnan(b.last_aims))


def test_a_nadir_fleet_keeps_the_footprint_view_and_no_aim():
    city = load_map("downtown")
    b = _belief(city)
    c = city.area.center
    view = b.in_view(_fleet(city, [c], pointable=False))
    assert np.all(np.isnan(b.last_aims))
    X, Y = np.meshgrid(b.xs, b.ys, indexing="ij")
    assert np.all(np.hypot(X - c[0], Y - c[1])[view] <= city.footprint_radius_m)


def test_the_view_table_covers_the_pointed_reach():
    city = _pointable_city("urban1")
    r = map_reach_m(city)
    assert r == float(pointable_reach_m(city.vehicle.altitude_m - TARGET_HEIGHT_M, math.radians(20.0),
                                        math.radians(60.0), 600.0))
    b = _belief(city)
    t = ViewTable(b, city, 200.0)
    d = np.hypot(t.goals_xy[:, None, 0] - b.cells_xy[None, :, 0], t.goals_xy[:, None, 1] - b.cells_xy[None, :, 1])
    assert np.all(d[t.seen] <= r)
    assert np.any(d[t.seen] > 3.0 * city.footprint_radius_m)  # far beyond the nadir cone of 20 deg
    nadir = ViewTable(_belief(load_map("urban1")), load_map("urban1"), 200.0)
    assert t.seen.sum() > 2 * nadir.seen.sum()
