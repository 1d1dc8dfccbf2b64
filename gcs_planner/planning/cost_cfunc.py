"""The horizon cost for compiled optimizers: ``Problem.kernel = horizon_kernel(problem)``.

:func:`horizon_kernel` returns ``(cfunc, args)`` for a
:class:`~gcs_planner.planning.cost.HorizonProblem`: the cfunc (:data:`gcs_planner.planning.cost_kernel.
horizon_cost_cfunc`) writes the weighted total of ``terms_kernel`` (column 4) into ``f``,
exactly what ``HorizonProblem.cost`` returns, and ``args`` are that problem's kernel inputs.
A cfunc is typed by its signature, so the CRO engine that calls it compiles once and caches on
disk (see :mod:`gcs_planner.optimizers.cro.engine`). The cfunc is defined in ``cost_kernel``
itself so that numba's source-hash cache can never pair it with an older kernel (see there).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from gcs_planner.planning.cost_kernel import HORIZON_COST_SIGNATURE, horizon_cost_cfunc

if TYPE_CHECKING:
    from gcs_planner.planning.cost import HorizonProblem

__all__ = ["HORIZON_COST_SIGNATURE", "horizon_cost_cfunc", "horizon_kernel"]


def horizon_kernel(problem: HorizonProblem) -> tuple[Any, tuple[Any, ...]]:
    """``(cfunc, args)`` for ``Problem(problem.cost, ..., kernel=horizon_kernel(problem))``."""

    def c(a: np.ndarray, dtype: Any) -> np.ndarray:
        a = np.ascontiguousarray(a, dtype=dtype)
        return a if a.flags.writeable else a.copy()

    uav, tgt, boxes, nbox, rasters, rorigin, consts = problem.kernel_inputs()
    args = (c(uav, np.float64), c(tgt, np.float64), c(boxes, np.float64), c(nbox, np.int64), c(rasters, np.uint8),
            c(rorigin, np.float64), c(consts, np.float64))
    return horizon_cost_cfunc, args
