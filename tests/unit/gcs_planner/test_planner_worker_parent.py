"""The planner's worker process ends with its ground station, even a SIGKILLed one.

A ground station killed with SIGKILL (a launcher's last resort, or the kernel's
``PR_SET_PDEATHSIG`` when the demo launcher itself was killed) cannot shut its pool down; the
worker must not live on as an orphan. Starts processes, hence the ``integration`` marker.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from tests.helpers.arduplane import gone
from tests.helpers.paths import REPO
from tests.helpers.processes import descendants, still_running

pytestmark = pytest.mark.integration

_HOST = textwrap.dedent("""
    import os, sys, time
    from gcs_planner.planner_worker import PlannerWorker
    w = PlannerWorker("process")
    print(w._executor.submit(os.getpid).result(120), flush=True)
    time.sleep(600)
""")


def test_worker_exits_when_its_ground_station_is_killed() -> None:
    host = subprocess.Popen([sys.executable, "-c", _HOST], cwd=REPO, stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        assert host.stdout is not None
        worker = int(host.stdout.readline())
        assert worker != host.pid and not gone(worker)
        started = descendants(host.pid)  # the worker and multiprocessing's resource tracker
        assert worker in started and len(started) >= 2, started
        host.send_signal(signal.SIGKILL)
        host.wait(10)
        assert not still_running(started), "the planner worker (or its tracker) outlived its killed ground station"
    finally:
        if host.poll() is None:
            host.kill()
            host.wait()
