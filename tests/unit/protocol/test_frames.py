"""Frames and units: ENU <-> geodetic, degE7, Euler <-> quaternion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.frames import (
    GeoOrigin,
    deg_e7,
    euler_to_quaternion,
    from_deg_e7,
    quaternion_to_euler,
)

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


def test_enu_geodetic_round_trip_and_directions() -> None:
    e = np.array([0.0, 1000.0, -750.0, 1500.0])
    n = np.array([0.0, 0.0, 1200.0, 1500.0])
    u = np.array([0.0, 200.0, 200.0, 50.0])
    lat, lon, alt = ORIGIN.enu_to_geodetic(e, n, u)
    assert (float(lat[0]), float(lon[0]), float(alt[0])) == pytest.approx((47.397742, 8.545594, 488.0))
    # 1 km east: latitude (almost) unchanged, longitude up by 1000 / (R cos lat).
    assert float(lat[1]) == pytest.approx(47.397742, abs=1e-4)
    dlon = math.degrees(1000.0 / (6378137.0 * math.cos(math.radians(47.397742))))
    assert float(lon[1]) - 8.545594 == pytest.approx(dlon, rel=5e-3)
    assert float(alt[1]) == pytest.approx(688.0, abs=0.2)
    assert float(lat[2]) > 47.397742 and float(lon[2]) < 8.545594  # north-west
    e2, n2, u2 = ORIGIN.geodetic_to_enu(lat, lon, alt)
    assert np.allclose(e2, e, atol=1e-6) and np.allclose(n2, n, atol=1e-6) and np.allclose(u2, u, atol=1e-6)


def test_deg_e7_round_trip() -> None:
    assert deg_e7(47.397742) == 473977420
    assert deg_e7(-122.0840575) == -1220840575
    assert isinstance(deg_e7(1.0), int)
    assert from_deg_e7(deg_e7(8.5455941)) == pytest.approx(8.5455941, abs=1e-7)
    # Good to ~1 cm on the ground.
    assert abs(from_deg_e7(deg_e7(12.34567891)) - 12.34567891) <= 0.5e-7


def test_known_quaternions() -> None:
    assert euler_to_quaternion(0.0, 0.0, 0.0) == pytest.approx((1.0, 0.0, 0.0, 0.0))
    c = math.cos(math.pi / 4)
    assert euler_to_quaternion(0.0, 0.0, math.pi / 2) == pytest.approx((c, 0.0, 0.0, c))  # yaw east
    assert euler_to_quaternion(math.radians(30.0), 0.0, 0.0) == pytest.approx(
        (math.cos(math.radians(15.0)), math.sin(math.radians(15.0)), 0.0, 0.0))  # right bank: +x
    # Non-unit input to the decoder is normalised.
    roll, pitch, yaw = quaternion_to_euler([2 * math.cos(0.2), 2 * math.sin(0.2), 0.0, 0.0])
    assert (roll, pitch, yaw) == pytest.approx((0.4, 0.0, 0.0))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    roll=st.floats(-math.pi + 1e-3, math.pi - 1e-3),
    pitch=st.floats(-math.pi / 2 + 1e-2, math.pi / 2 - 1e-2),
    yaw=st.floats(-math.pi + 1e-3, math.pi - 1e-3),
)
def test_euler_quaternion_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q = euler_to_quaternion(roll, pitch, yaw)
    assert math.fsum(x * x for x in q) == pytest.approx(1.0, abs=1e-12)
    r2, p2, y2 = quaternion_to_euler(q)
    assert (r2, p2, y2) == pytest.approx((roll, pitch, yaw), abs=1e-7)
