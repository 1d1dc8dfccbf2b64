"""The one angle wrap: [-pi, pi), the same bits as Python's float remainder."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from uavworld.angles import wrap_pi


def test_wrap_pi() -> None:
    a = np.array([0.0, math.pi, -math.pi, 3 * math.pi / 2, -3 * math.pi / 2, 7.0, -100.0])
    w = wrap_pi(a)
    assert np.all((w >= -math.pi) & (w < math.pi))
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))
    assert float(wrap_pi(math.pi)) == pytest.approx(-math.pi)


@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_wrap_pi_of_a_scalar_is_pythons_floored_remainder(a: float) -> None:
    assert float(wrap_pi(a)) == (a + math.pi) % (2 * math.pi) - math.pi
