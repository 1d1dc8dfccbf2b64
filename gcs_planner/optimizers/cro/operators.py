"""CRO's real-coded structure operators as pure functions (RCCRO; docs/method.md §1.6).

The random draws are arguments, so a test can check an operator by hand; the engines
(:mod:`gcs_planner.optimizers.cro.python_engine`, :mod:`gcs_planner.optimizers.cro.engine`) draw them
from the solve's generator. The neighbourhood step ``N(w)`` (one coordinate +
``c1 * N(0, 1)``, or every coordinate) lives in the engines' hot loops for speed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from uavworld.arrays import F64

__all__ = ["half_total_change", "uniform_crossover"]


def half_total_change(w: F64, idx: NDArray[np.intp], new: F64) -> F64:
    """Decomposition operator: children = copies of ``w`` with coordinates ``idx[k]`` set to ``new[k]``.

    Args:
        w: (dim,) parent structure.
        idx: (2, m) coordinates to change in each child (about half of them, chosen at
            random independently per child).
        new: (2, m) their new values (a ``c2 * c1`` Gaussian step from ``w`` or uniform in
            the bounds); the caller repairs the bounds.

    Returns:
        (2, dim) children.
    """
    kids = np.tile(w, (idx.shape[0], 1))
    np.put_along_axis(kids, idx, new, axis=1)
    return kids


def uniform_crossover(w1: F64, w2: F64, take_first: NDArray[np.bool_]) -> F64:
    """Synthesis operator ("probabilistic select"): coordinate from ``w1`` where ``take_first``, else ``w2``."""
    return np.where(take_first, w1, w2)
