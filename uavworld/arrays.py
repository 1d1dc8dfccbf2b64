"""Array type aliases shared by every package: one spelling of "an array of float64"."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["F64"]

#: An array of float64 (shapes are given in each docstring).
F64 = NDArray[np.float64]
