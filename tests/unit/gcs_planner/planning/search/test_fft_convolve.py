"""The belief's FFT convolution gives scipy.signal.fftconvolve's bits, without importing scipy.signal."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import fftconvolve as scipy_fftconvolve

from gcs_planner.planning.search.belief import disc_kernel
from gcs_planner.planning.search.fft_convolve import fftconvolve


@pytest.mark.parametrize(("shape", "radius"), [((75, 75), 1.0), ((75, 75), 4.5), ((40, 97), 2.2),
                                               ((2, 2), 1.0), ((60, 30), 30.0), ((3, 200), 7.0)])
def test_same_bits_as_scipy(shape: tuple[int, int], radius: float) -> None:
    rng = np.random.default_rng(7)
    grid = rng.random(shape) * (rng.random(shape) > 0.3)
    k = disc_kernel(radius)
    np.testing.assert_array_equal(fftconvolve(grid, k, mode="same"), scipy_fftconvolve(grid, k, mode="same"))
    support = (rng.random(shape) > 0.5).astype(bool)
    np.testing.assert_array_equal(fftconvolve(support.astype(np.float64), k, mode="same"),
                                  scipy_fftconvolve(support.astype(np.float64), k, mode="same"))


def test_other_inputs_go_to_scipy() -> None:
    a = np.arange(10.0)
    np.testing.assert_array_equal(fftconvolve(a, np.ones(3), mode="same"), scipy_fftconvolve(a, np.ones(3), mode="same"))
    g = np.random.default_rng(1).random((8, 9))
    np.testing.assert_array_equal(fftconvolve(g, np.ones((3, 3)), mode="full"),
                                  scipy_fftconvolve(g, np.ones((3, 3)), mode="full"))


def test_the_search_imports_no_scipy_signal() -> None:
    code = ("import sys, gcs_planner.planning.search.searcher, gcs_planner.fleet.known_fleet; "
            "print('scipy.signal' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
