"""A light install runs the quick start: ``gcs-planner demo`` without matplotlib, tqdm or Dask.

The demo launcher, the ground station and the simulator run as three processes, each unable to
import the optional 'tools' extra (:mod:`tests.helpers.no_extra`); a short lockstep run must
finish and report its truth log as usual.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.helpers.no_extra import without_extra_env
from tests.helpers.paths import REPO

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]


def test_demo_runs_without_the_tools_extra(tmp_path):
    run_dir = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_planner", "demo", "--lockstep", "--speedup", "0", "--duration", "5",
         "--no-rerun", "--max-evals", "200", "--run-dir", str(run_dir)],
        capture_output=True, text=True, cwd=REPO, env=without_extra_env(tmp_path / "site"), timeout=170,
        check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    for log in ("planner.log", "sim.log"):
        assert "is not installed (the 'tools' extra is blocked)" not in (run_dir / log).read_text(encoding="utf-8")
    demo = json.loads((run_dir / "demo.json").read_text(encoding="utf-8"))
    assert demo["truth"]["rows"] == 5 and demo["planner"]["decisions"] >= 5
