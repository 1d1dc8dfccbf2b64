"""The compiled horizon cost is never served from a numba cache built for an older kernel.

numba (0.68) keys a cache entry on the SHA-256 of the decorated function's source file. The
cfunc compiles ``terms_kernel`` into itself, so it must live in the kernel's own file: then any
edit of the kernel (or a ``git pull`` that changes it) changes the key. This test edits a copy
of ``cost_kernel.py`` between two fresh processes sharing one cache directory and checks that
the second process runs the edited code through the compiled cfunc.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import gcs_planner.planning.cost_kernel as kernel_module
from gcs_planner.planning.cost_cfunc import horizon_cost_cfunc
from tests.helpers.paths import REPO

ROOT = REPO

_PROBE = """
import numpy as np
from numba import njit
from kcopy._cost_kernel import horizon_cost_cfunc

@njit
def call(k, X, f, uav, tgt, boxes, nbox, rasters, rorigin, consts):
    k(X, f, uav, tgt, boxes, nbox, rasters, rorigin, consts)  # through the function pointer

uav = np.array([[0.0, 0.0, 0.0, 30.0, 200.0, 200.0 ** 2, 0.0, 1.0, 0.785, 0.0]])
tgt = np.array([[10.0, 30.0 * k] for k in range(1, 6)])
consts = np.array([1.0, 10.0, 100.0, 100.0, 0.1, 60.0, 0.5, 0.0, 5.0, 0.0, 0.0, 5.0, 1.0,
                   1.0, 100.0, 5.0, 10.0, 1.0, 1.0])
X = np.zeros((1, 5)); f = np.zeros(1)
call(horizon_cost_cfunc, X, f, uav, tgt, np.zeros((5, 1, 5)), np.zeros(5, dtype=np.int64),
     np.ones((1, 5, 1, 1), dtype=np.uint8), np.zeros((5, 2)), consts)
print(repr(float(f[0])))
"""


def _probe(pkg_parent: Path, cache_dir: Path) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir),
               PYTHONPATH=os.pathsep.join([str(pkg_parent), str(ROOT)]))
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def test_the_cfunc_is_defined_in_the_kernel_file() -> None:
    assert horizon_cost_cfunc.__wrapped__.__module__ == kernel_module.__name__


def test_an_edited_kernel_is_recompiled_not_served_from_the_cache(tmp_path) -> None:
    pkg = tmp_path / "kcopy"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    src = Path(kernel_module.__file__).read_text()
    shutil.copy(kernel_module.__file__, pkg / "_cost_kernel.py")
    cache = tmp_path / "numba_cache"
    first = _probe(tmp_path, cache)
    assert first < 0.0  # a straight pass over the target: seen at every step, a reward
    assert any(cache.rglob("*horizon_cost_cfunc*.nbi"))  # it was cached
    assert _probe(tmp_path, cache) == first  # same source: served from the cache, same value
    needle = "out[k, 4] = consts[13] * js"
    assert needle in src
    (pkg / "_cost_kernel.py").write_text(src.replace(needle, "out[k, 4] = 1000.0 + consts[13] * js"))
    assert _probe(tmp_path, cache) == first + 1000.0
