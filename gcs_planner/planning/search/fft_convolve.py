"""``fftconvolve(in1, in2, mode="same")`` of real 2-D grids without importing ``scipy.signal``.

The belief grid spreads and sums its mass with FFT convolutions. ``scipy.signal`` costs ~0.5 s
to import (it pulls in ``scipy.stats`` and ``scipy.interpolate``), on the ground station's way to
its first decision; ``scipy.fft`` is what its ``fftconvolve`` runs on. This is the same
computation, step for step (``scipy.signal._signaltools.fftconvolve`` of scipy 1.17: real
FFTs padded to ``next_fast_len`` of the full size, the product, the inverse, the centred part
of ``in1``'s shape), so the results are the same bits
(``tests/unit/gcs_planner/planning/search/test_fft_convolve.py`` checks it against scipy's). Inputs it
does not cover (not 2-D and real, an axis of length 1, a mode other than ``"same"``) are handed
to ``scipy.signal.fftconvolve`` itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import fft as sp_fft

from uavworld.arrays import F64

__all__ = ["fftconvolve"]


def fftconvolve(in1: Any, in2: Any, mode: str = "same") -> F64:
    """The ``mode`` part of the linear convolution of ``in1`` with ``in2`` (module doc)."""
    a = np.asarray(in1)
    b = np.asarray(in2)
    if (mode != "same" or a.ndim != 2 or b.ndim != 2 or min(a.shape) < 2 or min(b.shape) < 2
            or np.iscomplexobj(a) or np.iscomplexobj(b)):
        from scipy.signal import fftconvolve as scipy_fftconvolve

        out: F64 = scipy_fftconvolve(a, b, mode=mode)
        return out
    if a.dtype.kind in "iub":
        a = a.astype(np.float64)
    if b.dtype.kind in "iub":
        b = b.astype(np.float64)
    axes = [0, 1]
    shape = [a.shape[i] + b.shape[i] - 1 for i in axes]
    fshape = [sp_fft.next_fast_len(shape[i], True) for i in axes]
    ret = sp_fft.irfftn(sp_fft.rfftn(a, fshape, axes=axes) * sp_fft.rfftn(b, fshape, axes=axes), fshape, axes=axes)
    ret = ret[: shape[0], : shape[1]]
    start = [(ret.shape[i] - a.shape[i]) // 2 for i in axes]
    same: F64 = ret[start[0] : start[0] + a.shape[0], start[1] : start[1] + a.shape[1]].copy()
    return same
