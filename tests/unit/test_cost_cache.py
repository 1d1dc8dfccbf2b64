"""The compiled horizon cost is never served from a numba cache built for an older kernel."""

from __future__ import annotations

import os

import gcs_planner._cost_cfunc as cf


def test_newer_kernel_source_invalidates_the_cfunc_cache(tmp_path, monkeypatch) -> None:
    here, kernel = tmp_path / "_cost_cfunc.py", tmp_path / "_cost_kernel.py"
    here.write_text("# cfunc\n")
    kernel.write_text("# kernel\n")
    os.utime(here, (1_000_000, 1_000_000))
    os.utime(kernel, (2_000_000, 2_000_000))  # the kernel changed after the cfunc's file
    monkeypatch.setattr(cf, "__file__", str(here))
    monkeypatch.setattr(cf._cost_kernel, "__file__", str(kernel))
    assert cf._invalidate_stale_cache() is True
    assert here.stat().st_mtime > kernel.stat().st_mtime  # numba's stamp for the cfunc changed
    assert cf._invalidate_stale_cache() is False  # once only


def test_unchanged_kernel_leaves_the_cache_alone(tmp_path, monkeypatch) -> None:
    here, kernel = tmp_path / "_cost_cfunc.py", tmp_path / "_cost_kernel.py"
    here.write_text("# cfunc\n")
    kernel.write_text("# kernel\n")
    os.utime(kernel, (1_000_000, 1_000_000))
    os.utime(here, (2_000_000, 2_000_000))
    monkeypatch.setattr(cf, "__file__", str(here))
    monkeypatch.setattr(cf._cost_kernel, "__file__", str(kernel))
    assert cf._invalidate_stale_cache() is False
    assert here.stat().st_mtime == 2_000_000
