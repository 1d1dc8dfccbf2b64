"""Angle arithmetic shared by every package (pure): one wrap for headings and roll errors."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from uavworld.arrays import F64

__all__ = ["wrap_pi"]


def wrap_pi(angle: ArrayLike) -> F64:
    """Wrap an angle (rad) to [-pi, pi): ``(a + pi) mod 2 pi - pi``, floored (numpy's remainder).

    Scalars come back as 0-d arrays (``float(wrap_pi(a))`` for a Python float); the remainder is
    the same operation as Python's ``%`` on floats, so either gives the same bits.
    """
    a = np.asarray(angle, dtype=np.float64)
    out: F64 = (a + np.pi) % (2.0 * np.pi) - np.pi
    return out
