"""The launcher's processes with a stand-in SITL: lifetime, leases, signals and exit statuses.

The stand-in (tests.helpers.arduplane.write_standin) has ArduPlane SITL's command line and ports
but no autopilot, so these run everywhere; they start processes on loopback TCP, hence the
``integration`` marker. The real binary: tests/integration/test_arduplane_sitl.py.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

from tests.helpers.arduplane import (
    gone,
    launch,
    refused,
    until_ready,
    vehicle_lines,
    wait_gone,
    write_standin,
)
from tests.helpers.paths import REPO
from tools.ardupilot.allocation import InstancePorts, lease_instance
from tools.ardupilot.homes import Home
from tools.ardupilot.instances import WORKDIR_PREFIX, SitlFleet, SitlInstance, SitlStartError

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

FIRST = 950  # far above the numbers real fleets lease
CLI_FIRST = "970"
HOME = Home(47.4, 8.5, 488.0, 90.0)


@pytest.fixture
def standin(tmp_path):
    return write_standin(tmp_path / "arduplane")


def test_command_line_is_sitls(standin, tmp_path):
    with lease_instance(FIRST) as lease:
        inst = SitlInstance(binary=standin, lease=lease, sysid=2, home=HOME, speedup=8, log_path=tmp_path / "l.log",
                            defaults=[tmp_path / "plane.parm", tmp_path / "o.parm"])
        cmd = inst.command_line()
    assert cmd[0] == str(standin)
    for flag, value in (("--model", "plane"), ("--speedup", "8"), ("-I", str(lease.instance)), ("--sysid", "2"),
                        ("--home", HOME.arg()), ("--serial0", "tcp:0"),
                        ("--defaults", f"{tmp_path / 'plane.parm'},{tmp_path / 'o.parm'}")):
        assert cmd[cmd.index(flag) + 1] == value
    assert "--wipe" in cmd


def test_start_and_stop_leave_nothing(standin, tmp_path):
    lease = lease_instance(FIRST)
    inst = SitlInstance(binary=standin, lease=lease, sysid=1, home=HOME, speedup=4, defaults=[],
                        log_path=tmp_path / "run" / "sitl.log").start()
    pid, workdir, ports = inst.pid, inst.workdir, inst.ports
    assert inst.running and workdir is not None and workdir.is_dir()
    assert os.getpgid(pid) == pid  # its own session and group
    assert os.readlink(f"/proc/{pid}/cwd") == str(workdir)
    assert inst.stop() == -signal.SIGTERM
    assert gone(pid) and not workdir.exists() and not lease.held
    assert refused(ports.serial1) and refused(ports.serial2)
    assert "argv" in (tmp_path / "run" / "sitl.log").read_text()
    assert inst.stop() == -signal.SIGTERM  # idempotent


def test_sigterm_ignored_means_sigkill(standin, tmp_path, monkeypatch):
    monkeypatch.setenv("STANDIN_IGNORE_TERM", "1")
    inst = SitlInstance(binary=standin, lease=lease_instance(FIRST), sysid=1, home=HOME, speedup=4, defaults=[],
                        log_path=tmp_path / "sitl.log").start()
    assert inst.stop(timeout_s=0.5) == -signal.SIGKILL


def test_an_early_exit_is_reported_with_the_log(standin, tmp_path, monkeypatch):
    monkeypatch.setenv("STANDIN_EXIT", "1")
    lease = lease_instance(FIRST)
    inst = SitlInstance(binary=standin, lease=lease, sysid=1, home=HOME, speedup=4, defaults=[],
                        log_path=tmp_path / "sitl.log")
    with pytest.raises(SitlStartError, match="(?s)status 3.*something else went wrong") as exc:
        inst.start()
    assert not exc.value.ports_taken and not lease.held and inst.workdir is None


def test_a_fleet_moves_on_when_sitl_loses_a_port(standin, tmp_path, monkeypatch):
    # Another program takes a port between the check and SITL's bind: SITL says "bind failed".
    probe = lease_instance(FIRST)
    probe.release()
    monkeypatch.setenv("STANDIN_FAIL_INSTANCE", str(probe.instance))
    with SitlFleet(binary=standin, homes=[HOME, HOME], defaults=[], speedup=4, run_dir=tmp_path,
                   first_instance=probe.instance) as fleet:
        numbers = [i.instance for i in fleet.instances]
        assert numbers[0] > probe.instance and numbers[1] > numbers[0]
        assert [i.sysid for i in fleet.instances] == [1, 2]
        assert (tmp_path / "arduplane-sysid2.log").exists()
        pids = [i.pid for i in fleet.instances]
    assert all(gone(p) for p in pids)


def test_an_instance_dies_with_its_launcher_even_on_sigkill(standin, tmp_path):
    code = textwrap.dedent(f"""
        import time
        from pathlib import Path
        from tools.ardupilot.allocation import lease_instance
        from tools.ardupilot.homes import Home
        from tools.ardupilot.instances import SitlInstance
        inst = SitlInstance(binary=Path({str(standin)!r}), lease=lease_instance({FIRST}), sysid=1,
                            home=Home(47.4, 8.5, 488.0, 0.0), speedup=4, defaults=[],
                            log_path=Path({str(tmp_path / 'k.log')!r})).start()
        print(inst.pid, inst.instance, flush=True)
        time.sleep(60)
        """)
    launcher = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                                env={**os.environ, "PYTHONPATH": str(REPO)})
    assert launcher.stdout is not None
    pid, number = (int(x) for x in launcher.stdout.readline().split())
    assert not gone(pid)
    launcher.kill()  # no chance to clean up
    launcher.wait()
    assert wait_gone(pid)
    assert refused(InstancePorts(number).serial1)
    # its directory is left behind; the next start on that number removes it
    stale = list(Path(tempfile.gettempdir()).glob(f"{WORKDIR_PREFIX}I{number}-*"))
    assert stale
    again = SitlInstance(binary=standin, lease=lease_instance(number, number), sysid=1, home=HOME, speedup=4,
                         defaults=[], log_path=tmp_path / "again.log").start()
    assert not any(p.exists() for p in stale)
    again.stop()


def _lease_in_child(start, results, hold):
    lease = lease_instance(FIRST, check_ports=lambda ports: True)
    start.wait()
    results.put(lease.instance)
    hold.wait()  # keep it until every process has leased


def test_parallel_launchers_lease_different_numbers():
    ctx = multiprocessing.get_context("fork")
    start, hold, results = ctx.Event(), ctx.Event(), ctx.Queue()
    procs = [ctx.Process(target=_lease_in_child, args=(start, results, hold)) for _ in range(4)]
    for p in procs:
        p.start()
    start.set()
    got = [results.get(timeout=60) for _ in procs]
    hold.set()
    for p in procs:
        p.join(60)
    assert len(set(got)) == 4 and min(got) >= FIRST
    with lease_instance(FIRST, check_ports=lambda ports: True) as again:  # the dead processes' locks are free
        assert again.instance == FIRST


@pytest.mark.parametrize(("sig", "ignore_sigint"), [(signal.SIGTERM, False), (signal.SIGINT, True)])
def test_the_command_stops_everything_on_a_signal_with_status_0(standin, tmp_path, sig, ignore_sigint):
    proc = launch(standin, tmp_path / "run", "--count", "2", "--no-takeoff", "--first-instance", CLI_FIRST,
                  ignore_sigint=ignore_sigint)
    lines = until_ready(proc)
    vehicles = vehicle_lines(lines)
    assert [v["sysid"] for v in vehicles] == ["1", "2"]
    assert vehicles[0]["gcs"].startswith("tcp:127.0.0.1:") and vehicles[0]["mavproxy"].startswith("tcp:127.0.0.1:")
    assert lines[-1].startswith("ready count=2 takeoff=0")
    pids = [int(v["pid"]) for v in vehicles]
    assert not any(gone(p) for p in pids)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert out.strip().splitlines()[-1] == f"stopped signal={sig.name}"
    assert all(gone(p) for p in pids)
    assert (tmp_path / "run" / "sitl.json").exists() and (tmp_path / "run" / "arduplane.parm").exists()


def test_an_instance_that_ends_on_its_own_fails_the_command(standin, tmp_path):
    proc = launch(standin, tmp_path / "run", "--count", "2", "--no-takeoff", "--first-instance", CLI_FIRST)
    pids = [int(v["pid"]) for v in vehicle_lines(until_ready(proc))]
    os.kill(pids[1], signal.SIGKILL)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1 and "ended on its own" in err
    assert all(gone(p) for p in pids)


def test_a_failed_start_stops_the_rest_and_is_status_1(standin, tmp_path):
    proc = launch(standin, tmp_path / "run", "--count", "2", "--no-takeoff", "--first-instance", CLI_FIRST,
                  env={"STANDIN_EXIT": "1"})
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 1 and "exited with status 3" in err and "ready" not in out
