"""ArduPlane SITL processes owned by the launcher that started them, and fleets of them.

:class:`SitlInstance` is one ``arduplane`` process on a leased instance number
(:mod:`tools.ardupilot.allocation`), in a temporary directory of its own (its ``eeprom.bin``;
removed at stop), with its output in a log file the caller names. Its command line:

- ``--model plane --speedup S -I N --sysid K --home LAT,LON,ALT,YAW --wipe``: ArduPilot's
  built-in plane physics, free-running at S times the wall clock (ArduPilot's lockstep is with
  its physics backend, not with any MAVLink peer), clean parameters every start;
- ``--defaults plane.parm,overlay.parm`` (:mod:`tools.ardupilot.params`);
- ``--serial0 tcp:0``: by default SERIAL0 waits in ``accept()`` and SERIAL1/SERIAL2 are not
  even opened until someone connects to it; as a plain TCP server it does not block the boot
  (``libraries/AP_HAL_SITL/UARTDriver.cpp``).

Lifetime (no orphan autopilot may keep its ports):

- each instance runs in its own session (``setsid``), so a terminal's Ctrl-C reaches the
  launcher only, and the launcher stops it;
- on Linux it gets ``PR_SET_PDEATHSIG`` = SIGKILL: it dies with the launcher even when the
  launcher is SIGKILLed. The kernel sends that signal when the *thread* that started it ends,
  so start instances from a thread that lives as long as they should (the main thread);
- :meth:`SitlInstance.stop` sends SIGTERM to its process group, waits, then SIGKILL; the
  instance number's lease is released once the process is gone. Every running instance is also
  stopped at interpreter exit (``atexit``), and :class:`SitlFleet` is a context manager.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import IO

from tools.ardupilot.allocation import InstanceLease, lease_instance
from tools.ardupilot.homes import Home
from tools.processes import die_with_parent

__all__ = ["SitlFleet", "SitlInstance", "SitlStartError", "stop_all"]

log = logging.getLogger(__name__)

#: Prefix of an instance's temporary directory (``<prefix>I<N>-<random>`` in the temp dir).
WORKDIR_PREFIX = "cotrack-arduplane-"
_RUNNING: set[SitlInstance] = set()
_RUNNING_LOCK = threading.Lock()


def _listening_tcp_ports() -> set[int] | None:
    """TCP ports in LISTEN state in this network namespace (Linux ``/proc/net/tcp*``), or None."""
    found: set[int] = set()
    read_any = False
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(table, encoding="ascii") as fh:
                lines = fh.readlines()[1:]
        except OSError:
            continue
        read_any = True
        for line in lines:
            fields = line.split()
            if len(fields) > 3 and fields[3] == "0A":  # TCP_LISTEN
                found.add(int(fields[1].rsplit(":", 1)[1], 16))
    return found if read_any else None


def _sweep_stale_workdirs(instance: int) -> None:
    """Remove directories a SIGKILLed launcher left for ``instance`` (we hold its lease)."""
    for stale in Path(tempfile.gettempdir()).glob(f"{WORKDIR_PREFIX}I{instance}-*"):
        shutil.rmtree(stale, ignore_errors=True)


class SitlStartError(RuntimeError):
    """An instance exited or did not open its ports in time; the message quotes its log."""

    def __init__(self, message: str, *, ports_taken: bool = False) -> None:
        super().__init__(message)
        #: True when SITL reported a port it could not bind (another program took it).
        self.ports_taken = ports_taken


class SitlInstance:
    """One ArduPlane SITL process (see the module docstring).

    Args:
        binary: the ``arduplane`` executable.
        lease: the instance number it runs on; released by :meth:`stop`.
        sysid: its MAVLink system id (``--sysid``).
        home: its ``--home``.
        speedup: ``--speedup``, sim seconds per wall second (> 0).
        defaults: ``--defaults`` files, in order (later ones override earlier ones).
        log_path: file for its standard output and error (overwritten).
    """

    def __init__(self, *, binary: Path, lease: InstanceLease, sysid: int, home: Home, speedup: float,
                 defaults: Sequence[Path], log_path: Path) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup!r}")
        if not 1 <= sysid <= 254:
            raise ValueError(f"sysid must be in 1..254, got {sysid}")
        self.binary = Path(binary)
        self.lease = lease
        self.ports = lease.ports
        self.sysid = sysid
        self.home = home
        self.speedup = float(speedup)
        self.defaults = tuple(Path(p) for p in defaults)
        self.log_path = Path(log_path)
        self.workdir: Path | None = None
        self.proc: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None

    @property
    def instance(self) -> int:
        """The instance number (``-I``)."""
        return self.ports.instance

    @property
    def pid(self) -> int | None:
        """The process id while started, else None."""
        return self.proc.pid if self.proc is not None else None

    @property
    def running(self) -> bool:
        """True while the process runs."""
        return self.proc is not None and self.proc.poll() is None

    def url(self, serial: int, host: str = "127.0.0.1") -> str:
        """``tcp:HOST:PORT`` of SERIAL1 (the ground station's) or SERIAL2 (MAVProxy's)."""
        port = {1: self.ports.serial1, 2: self.ports.serial2}[serial]
        return f"tcp:{host}:{port}"

    def command_line(self) -> list[str]:
        """The argument vector the process is started with."""
        cmd = [str(self.binary), "--model", "plane", "--speedup", f"{self.speedup:g}",
               "-I", str(self.instance), "--sysid", str(self.sysid), "--home", self.home.arg(),
               "--wipe", "--serial0", "tcp:0"]
        if self.defaults:
            cmd += ["--defaults", ",".join(str(p) for p in self.defaults)]
        return cmd

    def start(self, ready_timeout_s: float = 30.0) -> SitlInstance:
        """Start the process and wait until SERIAL1 and SERIAL2 listen.

        Raises:
            SitlStartError: the process exited first, or the ports did not open within
                ``ready_timeout_s`` wall seconds (the process is stopped then).
        """
        if self.proc is not None:
            raise RuntimeError(f"SITL instance {self.instance} already started")
        _sweep_stale_workdirs(self.instance)
        self.workdir = Path(tempfile.mkdtemp(prefix=f"{WORKDIR_PREFIX}I{self.instance}-"))
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "wb")  # noqa: SIM115 (closed by stop)
        parent = os.getpid()
        self.proc = subprocess.Popen(self.command_line(), cwd=self.workdir, stdin=subprocess.DEVNULL,
                                     stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True,
                                     preexec_fn=lambda: die_with_parent(parent))
        with _RUNNING_LOCK:
            _RUNNING.add(self)
        log.info("SITL instance %d (sysid %d) started, pid %d: %s", self.instance, self.sysid,
                 self.proc.pid, " ".join(self.command_line()))
        try:
            self._wait_listening(ready_timeout_s)
        except BaseException:
            self.stop()
            raise
        return self

    def _wait_listening(self, timeout_s: float) -> None:
        assert self.proc is not None
        wanted = {self.ports.serial1, self.ports.serial2}
        deadline = time.monotonic() + timeout_s
        while True:
            code = self.proc.poll()
            if code is not None:
                tail = self.log_tail()
                raise SitlStartError(f"ArduPlane SITL instance {self.instance} (sysid {self.sysid}) exited "
                                     f"with status {code} before opening its ports; {self.log_path} ends:\n{tail}",
                                     ports_taken="bind failed" in tail)
            listening = _listening_tcp_ports()
            if listening is None:  # no /proc: a connection probe (SITL takes the next client after it)
                listening = set()
                for port in wanted:
                    with contextlib.suppress(OSError):
                        socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                        listening.add(port)
            if wanted <= listening:
                return
            if time.monotonic() > deadline:
                raise SitlStartError(f"ArduPlane SITL instance {self.instance} (sysid {self.sysid}) did not "
                                     f"open TCP {sorted(wanted)} within {timeout_s:g} s; {self.log_path} ends:\n"
                                     f"{self.log_tail()}")
            time.sleep(0.02)

    def log_tail(self, lines: int = 12) -> str:
        """The last ``lines`` lines of the instance's log."""
        try:
            text = self.log_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return "(no log)"
        return "\n".join(text.splitlines()[-lines:])

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGTERM the process group, wait ``timeout_s``, then SIGKILL; clean up (idempotent).

        Returns:
            The exit status (negative: killed by that signal), None when never started.
        """
        code: int | None = None
        proc = self.proc
        if proc is not None:
            if proc.poll() is None:
                self._signal_group(signal.SIGTERM)
                try:
                    proc.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    log.warning("SITL instance %d (pid %d) ignored SIGTERM for %g s: SIGKILL",
                                self.instance, proc.pid, timeout_s)
                    self._signal_group(signal.SIGKILL)
                    proc.wait()
            code = proc.returncode
        if self._log is not None:
            self._log.close()
            self._log = None
        if self.workdir is not None:
            shutil.rmtree(self.workdir, ignore_errors=True)
            self.workdir = None
        self.lease.release()
        with _RUNNING_LOCK:
            _RUNNING.discard(self)
        return code

    def _signal_group(self, sig: signal.Signals) -> None:
        assert self.proc is not None
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, sig)  # its own session: the group id is its pid

    def __repr__(self) -> str:
        return f"SitlInstance(instance={self.instance}, sysid={self.sysid}, pid={self.pid})"


class SitlFleet:
    """N SITL instances started together and stopped together (a context manager).

    Args:
        binary: the ``arduplane`` executable.
        homes: one :class:`~tools.ardupilot.homes.Home` per vehicle; vehicle k gets sysid k + 1.
        defaults: ``--defaults`` files for every instance, in order.
        speedup: ``--speedup``.
        run_dir: where each instance's log goes (``arduplane-sysid<K>.log``).
        first_instance: the lowest instance number to lease.
        start_attempts: how often a vehicle is started on a new instance number when another
            program took one of its ports between the check and SITL's bind.
    """

    def __init__(self, *, binary: Path, homes: Sequence[Home], defaults: Sequence[Path], speedup: float,
                 run_dir: Path, first_instance: int = 0, start_attempts: int = 3) -> None:
        if not homes:
            raise ValueError("a fleet needs at least one vehicle")
        self.binary = Path(binary)
        self.homes = tuple(homes)
        self.defaults = tuple(defaults)
        self.speedup = float(speedup)
        self.run_dir = Path(run_dir)
        self.first_instance = first_instance
        self.start_attempts = start_attempts
        self.instances: list[SitlInstance] = []

    def start(self, ready_timeout_s: float = 30.0) -> SitlFleet:
        """Lease instance numbers and start every instance (stopping them all on any failure)."""
        try:
            for k, home in enumerate(self.homes):
                self.instances.append(self._start_one(k + 1, home, ready_timeout_s))
        except BaseException:
            self.stop()
            raise
        return self

    def _start_one(self, sysid: int, home: Home, ready_timeout_s: float) -> SitlInstance:
        first = self.first_instance
        for attempt in range(1, self.start_attempts + 1):
            lease = lease_instance(first)
            inst = SitlInstance(binary=self.binary, lease=lease, sysid=sysid, home=home, speedup=self.speedup,
                                defaults=self.defaults, log_path=self.run_dir / f"arduplane-sysid{sysid}.log")
            try:
                return inst.start(ready_timeout_s)
            except SitlStartError as exc:
                if not exc.ports_taken or attempt == self.start_attempts:
                    raise
                log.warning("SITL instance %d lost a port to another program; trying the next number",
                            lease.instance)
                first = lease.instance + 1
        raise AssertionError("unreachable")

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop every instance (all signalled first, then waited for)."""
        for inst in self.instances:
            if inst.running:
                inst._signal_group(signal.SIGTERM)
        for inst in self.instances:
            inst.stop(timeout_s)

    def __enter__(self) -> SitlFleet:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()


def stop_all() -> None:
    """Stop every instance this process started and has not stopped yet."""
    with _RUNNING_LOCK:
        running = list(_RUNNING)
    for inst in running:
        inst.stop()


atexit.register(stop_all)
