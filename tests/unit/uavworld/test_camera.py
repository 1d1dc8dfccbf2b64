"""The pointable camera model: pointing, tilt limit, slew, cone, reach, and the [sensor] keys."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavworld.camera import (
    NADIR_PITCH,
    boresight,
    clamp_tilt,
    in_cone,
    pointable_reach_m,
    pointing_to,
    slew,
    visible_pointed,
)
from uavworld.map import MapError, load_map, map_to_toml, parse_map
from uavworld.visibility import TARGET_HEIGHT_M

NO_BUILDINGS = np.zeros((0, 5))


def test_boresight_conventions() -> None:
    np.testing.assert_allclose(boresight(0.0, NADIR_PITCH), [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(boresight(0.0, 0.0), [0.0, 1.0, 0.0], atol=1e-12)  # north
    np.testing.assert_allclose(boresight(math.pi / 2, 0.0), [1.0, 0.0, 0.0], atol=1e-12)  # east


def test_pointing_to_round_trips_through_boresight() -> None:
    cam = np.array([10.0, -20.0, 200.0])
    tgt = np.array([310.0, 380.0, 0.5])
    yaw, pitch = pointing_to(cam, tgt)
    d = tgt - cam
    np.testing.assert_allclose(boresight(yaw, pitch), d / np.linalg.norm(d), atol=1e-12)
    y0, p0 = pointing_to(cam, np.array([10.0, -20.0, 0.0]))
    assert float(y0) == 0.0 and float(p0) == pytest.approx(NADIR_PITCH)


def test_clamp_tilt_keeps_yaw_and_limits_pitch() -> None:
    y, p = clamp_tilt(1.0, math.radians(-10.0), math.radians(60.0))
    assert float(y) == 1.0 and float(p) == pytest.approx(math.radians(-30.0))
    _, p2 = clamp_tilt(1.0, math.radians(-80.0), math.radians(60.0))
    assert float(p2) == pytest.approx(math.radians(-80.0))


@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-1.5, -0.1), st.floats(-math.pi, math.pi), st.floats(-1.5, -0.1),
       st.floats(0.001, 1.0))
def test_slew_moves_at_most_the_step_and_lands_when_close(y0: float, p0: float, y1: float, p1: float,
                                                           step: float) -> None:
    a, b = boresight(y0, p0), boresight(y1, p1)
    total = math.acos(float(np.clip(a @ b, -1.0, 1.0)))
    y, p = slew(y0, p0, y1, p1, step)
    c = boresight(y, p)
    moved = math.acos(float(np.clip(a @ c, -1.0, 1.0)))
    left = math.acos(float(np.clip(c @ b, -1.0, 1.0)))
    assert moved <= step + 1e-9
    if total <= step:
        assert left < 1e-6  # acos near 1 resolves ~1.5e-8 only
    else:  # on the great circle: what it moved plus what is left is the whole way
        assert moved + left == pytest.approx(total, abs=1e-7)


def test_in_cone_half_angle_and_range() -> None:
    cam = np.array([0.0, 0.0, 200.0])
    yaw, pitch = pointing_to(cam, np.array([300.0, 0.0, TARGET_HEIGHT_M]))
    half = math.radians(20.0)
    assert in_cone(cam, yaw, pitch, np.array([300.0, 0.0, TARGET_HEIGHT_M]), half, 600.0)
    assert not in_cone(cam, yaw, pitch, np.array([300.0, 0.0, TARGET_HEIGHT_M]), half, 300.0)  # 360 m slant
    assert not in_cone(cam, yaw, pitch, np.array([0.0, 0.0, TARGET_HEIGHT_M]), half, 600.0)  # 56 deg off
    assert not in_cone(cam, yaw, pitch, np.array([-300.0, 0.0, TARGET_HEIGHT_M]), half, 600.0)  # behind


def test_visible_pointed_is_blocked_by_a_building_between() -> None:
    cam = np.array([0.0, 0.0, 200.0])
    tgt_xy = np.array([300.0, 0.0])
    yaw, pitch = pointing_to(cam, np.array([300.0, 0.0, TARGET_HEIGHT_M]))
    wall = np.array([[250.0, -20.0, 260.0, 20.0, 60.0]])
    assert visible_pointed(cam, yaw, pitch, tgt_xy, NO_BUILDINGS, math.radians(20.0), 600.0)
    assert not visible_pointed(cam, yaw, pitch, tgt_xy, wall, math.radians(20.0), 600.0)


def test_reach_is_the_edge_of_what_an_ideally_pointed_gimbal_sees() -> None:
    half, tilt, rng = math.radians(20.0), math.radians(60.0), 600.0
    h = 200.0 - TARGET_HEIGHT_M
    reach = float(pointable_reach_m(h, half, tilt, rng))
    assert reach == pytest.approx(math.sqrt(rng**2 - h**2))  # range-bound at 200 m (tilt allows 1131 m)
    cam = np.array([0.0, 0.0, 200.0])
    for d, seen in ((reach - 0.5, True), (reach + 0.5, False)):
        tgt = np.array([d, 0.0, TARGET_HEIGHT_M])
        y, p = clamp_tilt(*pointing_to(cam, tgt), tilt)
        assert bool(in_cone(cam, y, p, tgt, half, rng)) is seen
    # tilt-bound when the range is long: the edge is at max_tilt + half_angle off nadir
    r2 = float(pointable_reach_m(h, half, math.radians(30.0), 5000.0))
    assert r2 == pytest.approx(h * math.tan(math.radians(50.0)))
    assert float(pointable_reach_m(700.0, half, tilt, rng)) == 0.0


def test_sensor_keys_read_written_and_refused() -> None:
    nadir = load_map("urban1")
    assert nadir.sensor.gimbal == "nadir" and not nadir.sensor.pointable
    text = map_to_toml(nadir)
    assert "gimbal" not in text and "max_tilt_deg" not in text  # nadir files as before
    pointable_text = text.replace("[sensor]\n", '[sensor]\ngimbal = "pointable"\nmax_range_m = 500\n')
    p = parse_map(pointable_text, source="p.toml")
    assert p.sensor.pointable and p.sensor.max_range_m == 500.0 and p.sensor.max_tilt_deg == 60.0
    assert parse_map(map_to_toml(p), source="p2.toml").sensor == p.sensor
    with pytest.raises(MapError, match="applies to gimbal"):
        parse_map(text.replace("[sensor]\n", "[sensor]\nmax_tilt_deg = 30\n"), source="n.toml")
    with pytest.raises(MapError, match="must be one of"):
        parse_map(text.replace("[sensor]\n", '[sensor]\ngimbal = "turret"\n'), source="t.toml")
    with pytest.raises(MapError, match="max_tilt_deg"):
        parse_map(pointable_text.replace("max_range_m = 500", "max_tilt_deg = 95"), source="b.toml")
