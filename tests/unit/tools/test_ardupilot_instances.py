"""Process lifetime of SITL instances (tools.ardupilot.instances), with a stand-in binary.

The stand-in is a small Python program with ArduPlane SITL's command line: it listens on
SERIAL1/SERIAL2 of its ``-I`` instance, or fails like SITL does when a port is taken, and
runs until signalled. The real binary is exercised in tests/integration/test_arduplane_sitl.py.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest

from tests.helpers.paths import REPO
from tools.ardupilot.allocation import InstancePorts, lease_instance
from tools.ardupilot.homes import Home
from tools.ardupilot.instances import WORKDIR_PREFIX, SitlFleet, SitlInstance, SitlStartError

FIRST = 950  # far above the numbers real fleets lease
HOME = Home(47.4, 8.5, 488.0, 90.0)

FAKE = textwrap.dedent(f"""\
    #!{sys.executable}
    import os, signal, socket, sys, time
    args = sys.argv[1:]
    n = int(args[args.index("-I") + 1])
    fail_at = int(os.environ.get("FAKE_FAIL_INSTANCE", "-1"))
    print("argv", " ".join(args), flush=True)
    if n == fail_at:
        print(f"bind failed on port {{5762 + 10 * n}} - Address already in use", flush=True)
        sys.exit(1)
    if os.environ.get("FAKE_EXIT"):
        print("something else went wrong", flush=True)
        sys.exit(3)
    socks = []
    for port in (5762 + 10 * n, 5763 + 10 * n):
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("0.0.0.0", port))
        s.listen(5)
        socks.append(s)
    if os.environ.get("FAKE_IGNORE_TERM"):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    while True:
        time.sleep(0.1)
    """)


@pytest.fixture
def fake(tmp_path):
    path = tmp_path / "arduplane"
    path.write_text(FAKE)
    path.chmod(0o755)
    return path


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _refused(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
    except ConnectionRefusedError:
        return True
    return False


def test_command_line_is_sitls(fake, tmp_path):
    lease = lease_instance(FIRST)
    inst = SitlInstance(binary=fake, lease=lease, sysid=2, home=HOME, speedup=8, log_path=tmp_path / "l.log",
                        defaults=[tmp_path / "plane.parm", tmp_path / "o.parm"])
    cmd = inst.command_line()
    lease.release()
    assert cmd[0] == str(fake)
    for flag, value in (("--model", "plane"), ("--speedup", "8"), ("-I", str(lease.instance)), ("--sysid", "2"),
                        ("--home", HOME.arg()), ("--serial0", "tcp:0"),
                        ("--defaults", f"{tmp_path / 'plane.parm'},{tmp_path / 'o.parm'}")):
        assert cmd[cmd.index(flag) + 1] == value
    assert "--wipe" in cmd


def test_start_and_stop_leave_nothing(fake, tmp_path):
    lease = lease_instance(FIRST)
    inst = SitlInstance(binary=fake, lease=lease, sysid=1, home=HOME, speedup=4, defaults=[],
                        log_path=tmp_path / "run" / "sitl.log").start()
    pid, workdir, ports = inst.pid, inst.workdir, inst.ports
    assert inst.running and workdir is not None and workdir.is_dir()
    assert os.getpgid(pid) == pid  # its own session and group
    assert str(workdir) in os.readlink(f"/proc/{pid}/cwd")
    assert inst.stop() == -signal.SIGTERM
    assert _gone(pid) and not workdir.exists() and not lease.held
    assert _refused(ports.serial1) and _refused(ports.serial2)
    assert "argv" in (tmp_path / "run" / "sitl.log").read_text()
    assert inst.stop() == -signal.SIGTERM  # idempotent


def test_sigterm_ignored_means_sigkill(fake, tmp_path, monkeypatch):
    monkeypatch.setenv("FAKE_IGNORE_TERM", "1")
    inst = SitlInstance(binary=fake, lease=lease_instance(FIRST), sysid=1, home=HOME, speedup=4, defaults=[],
                        log_path=tmp_path / "sitl.log").start()
    t0 = time.monotonic()
    assert inst.stop(timeout_s=0.5) == -signal.SIGKILL
    assert time.monotonic() - t0 < 5


def test_an_early_exit_is_reported_with_the_log(fake, tmp_path, monkeypatch):
    monkeypatch.setenv("FAKE_EXIT", "1")
    lease = lease_instance(FIRST)
    inst = SitlInstance(binary=fake, lease=lease, sysid=1, home=HOME, speedup=4, defaults=[],
                        log_path=tmp_path / "sitl.log")
    with pytest.raises(SitlStartError, match="(?s)status 3.*something else went wrong") as exc:
        inst.start()
    assert not exc.value.ports_taken and not lease.held and inst.workdir is None


def test_a_fleet_moves_on_when_sitl_loses_a_port(fake, tmp_path, monkeypatch):
    # Another program takes a port between the check and SITL's bind: SITL says "bind failed".
    first = lease_instance(FIRST)
    first.release()
    monkeypatch.setenv("FAKE_FAIL_INSTANCE", str(first.instance))
    with SitlFleet(binary=fake, homes=[HOME, HOME], defaults=[], speedup=4, run_dir=tmp_path,
                   first_instance=first.instance) as fleet:
        numbers = [i.instance for i in fleet.instances]
        assert numbers[0] > first.instance and numbers[1] > numbers[0]
        assert [i.sysid for i in fleet.instances] == [1, 2]
        assert (tmp_path / "arduplane-sysid2.log").exists()
        pids = [i.pid for i in fleet.instances]
    assert all(_gone(p) for p in pids)


def test_an_instance_dies_with_its_launcher_even_on_sigkill(fake, tmp_path):
    # The launcher is a child python; SIGKILL gives it no chance to clean up.
    launcher = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from pathlib import Path
        from tools.ardupilot.allocation import lease_instance
        from tools.ardupilot.homes import Home
        from tools.ardupilot.instances import SitlInstance
        inst = SitlInstance(binary=Path({str(fake)!r}), lease=lease_instance({FIRST}), sysid=1,
                            home=Home(47.4, 8.5, 488.0, 0.0), speedup=4, defaults=[],
                            log_path=Path({str(tmp_path / 'k.log')!r})).start()
        print(inst.pid, inst.instance, flush=True)
        time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert launcher.stdout is not None
    pid, number = (int(x) for x in launcher.stdout.readline().split())
    assert not _gone(pid)
    launcher.kill()
    launcher.wait()
    deadline = time.monotonic() + 10
    while not _gone_or_zombie(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _gone_or_zombie(pid)
    assert _refused(InstancePorts(number).serial1)
    # its directory is left behind; the next start on that number removes it
    stale = list(Path(tempfile.gettempdir()).glob(f"{WORKDIR_PREFIX}I{number}-*"))
    assert stale
    again = SitlInstance(binary=fake, lease=lease_instance(number, number), sysid=1, home=HOME, speedup=4,
                         defaults=[], log_path=tmp_path / "again.log").start()
    assert not any(p.exists() for p in stale)
    again.stop()


def _gone_or_zombie(pid: int) -> bool:
    """True when ``pid`` no longer runs (an orphan is reaped by init, possibly a moment later)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] == "Z"
    except FileNotFoundError:
        return True
