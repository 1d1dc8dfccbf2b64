"""The horizon cost as a ``numba.cfunc`` for compiled optimizers (``Problem.kernel``).

Private to the planner core. :func:`horizon_kernel` returns ``(cfunc, args)`` for a
:class:`~gcs_planner.cost.HorizonProblem`: the cfunc writes the weighted total of
:func:`gcs_planner._cost_kernel.terms_kernel` (column 4) into ``f``, exactly what
``HorizonProblem.cost`` returns, and ``args`` are that problem's kernel inputs. A cfunc is
typed by its signature, so the CRO engine that calls it compiles once and caches on disk
(see :mod:`gcs_planner.optimizers.cro_engine`). Compiled on first use (import of this module).

Numba's on-disk cache is keyed on *this* file's modification time and size only, yet the
cfunc compiles ``terms_kernel`` (in ``_cost_kernel``) into itself. So that a changed kernel
(an edit, a ``git pull``) can never be served from a stale cache, importing this module bumps
this file's modification time whenever ``_cost_kernel.py`` is newer, which makes numba rebuild
the cfunc once (:func:`_invalidate_stale_cache`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import cfunc, types

from gcs_planner import _cost_kernel
from gcs_planner._cost_kernel import terms_kernel

if TYPE_CHECKING:
    from gcs_planner.cost import HorizonProblem

__all__ = ["HORIZON_COST_SIGNATURE", "horizon_cost_cfunc", "horizon_kernel"]



def _invalidate_stale_cache() -> bool:
    """Touch this file if ``_cost_kernel.py`` is newer (see the module docstring).

    Returns True when the file was touched. A read-only install is left alone (then its
    cache, if any, was built from the same files).
    """
    here, kernel = Path(__file__), Path(_cost_kernel.__file__)
    try:
        if kernel.stat().st_mtime > here.stat().st_mtime:
            os.utime(here)
            return True
    except OSError:
        pass
    return False


_invalidate_stale_cache()

_f8 = types.float64
HORIZON_COST_SIGNATURE = types.void(
    _f8[:, ::1],  # X (n, N*L)
    _f8[::1],  # f (n,) out
    _f8[:, ::1],  # uav (N, 10)
    _f8[:, ::1],  # target prediction (L_tot, 2)
    _f8[:, :, ::1],  # boxes (L_tot, B, 5)
    types.int64[::1],  # nbox (L_tot,)
    types.uint8[:, :, :, ::1],  # rasters (K, L_tot, G, G)
    _f8[:, ::1],  # raster origins (L_tot, 2)
    _f8[::1],  # consts
)


@cfunc(HORIZON_COST_SIGNATURE, cache=True)
def horizon_cost_cfunc(X, f, uav, tgt, boxes, nbox, rasters, rorigin, consts):  # type: ignore
    """f[r] = J(X[r]) (the weighted total of ``terms_kernel``)."""
    n = X.shape[0]
    out = np.empty((n, 5))
    terms_kernel(X, uav, tgt, boxes, nbox, rasters, rorigin, consts, out)
    for r in range(n):
        f[r] = out[r, 4]


def horizon_kernel(problem: "HorizonProblem") -> tuple[Any, tuple[Any, ...]]:
    """``(cfunc, args)`` for ``Problem(problem.cost, ..., kernel=horizon_kernel(problem))``."""

    def c(a: np.ndarray, dtype: Any) -> np.ndarray:
        a = np.ascontiguousarray(a, dtype=dtype)
        return a if a.flags.writeable else a.copy()

    args = (c(problem._uav, np.float64), c(problem.target_pred, np.float64),
            c(problem._boxes, np.float64), c(problem._nbox, np.int64), c(problem._rasters, np.uint8),
            c(problem._rorigin, np.float64), c(problem._consts, np.float64))
    return horizon_cost_cfunc, args
