"""Child processes a launcher owns: none outlives it, each is stopped with a bounded wait.

What ``gcs-planner demo`` (:mod:`tools.demo`) needs to own the ground station and the
simulator the way :mod:`tools.ardupilot.instances` owns SITL instances:

- :class:`StopSignals`: explicit handlers for SIGINT, SIGTERM and SIGHUP that only record the
  first signal and set an event the launcher's waits watch. Explicit, because a shell starts
  ``cmd &`` with SIGINT ignored and Python then installs no ``KeyboardInterrupt`` handler of
  its own (``kill -INT`` would do nothing); and no exception is raised in the middle of a wait
  or a ``finally`` (a ``KeyboardInterrupt`` there is how a Ctrl-C used to lose the exit status).
- :class:`OwnedChild`: a child in its own session (``setsid``: its own process group, so a
  terminal's Ctrl-C reaches the launcher only and the launcher decides the order of the stop),
  with ``PR_SET_PDEATHSIG`` = SIGKILL on Linux (it dies with the launcher even when the launcher
  is SIGKILLed; the kernel sends it when the *thread* that started the child ends, so start
  children from the main thread), with SIGINT back to its default disposition (a forwarded
  SIGINT works even when the launcher was started with it ignored), its output copied line by
  line to a log file, and :meth:`OwnedChild.stop`: the signal to the child, a bounded wait, then
  SIGKILL to its whole process group; whatever of the group is left after the child ended (a
  worker it did not reap) is killed too.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

__all__ = ["STOP_SIGNALS", "OwnedChild", "StopSignals", "die_with_parent", "group_alive"]

#: The signals that stop a launcher (and are forwarded to what it started).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_PR_SET_PDEATHSIG = 1


def _libc_prctl() -> Any:
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


#: ``prctl`` from the C library, resolved before any fork (None off Linux).
_PRCTL = _libc_prctl()


def die_with_parent(parent_pid: int) -> None:
    """In a child between fork and exec: SIGKILL when the parent goes; SIGINT back to default."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os.kill(os.getpid(), signal.SIGKILL)


def group_alive(pgid: int) -> bool:
    """True while any process of process group ``pgid`` exists (zombies included)."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class StopSignals:
    """Explicit SIGINT/SIGTERM/SIGHUP handlers recording the first signal (a context manager).

    ``with StopSignals() as stop:`` installs them; leaving the block restores the previous
    handlers. :attr:`event` is set by any of them; :attr:`signal` is the first one received.
    Handlers are installed from the main thread only (Python's rule).
    """

    def __init__(self, signals: Sequence[signal.Signals] = STOP_SIGNALS) -> None:
        self.signals = tuple(signals)
        self.event = threading.Event()
        self.signal: signal.Signals | None = None
        self._previous: dict[signal.Signals, Any] = {}

    def handler(self, signum: int, frame: FrameType | None) -> None:
        """The handler: record the first signal, set the event (never raises)."""
        if self.signal is None:
            self.signal = signal.Signals(signum)
        self.event.set()

    @property
    def requested(self) -> bool:
        """True once a stop signal arrived."""
        return self.event.is_set()

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` wall seconds for a stop signal; True if one arrived."""
        return self.event.wait(timeout_s)

    def __enter__(self) -> StopSignals:
        for sig in self.signals:
            self._previous[sig] = signal.signal(sig, self.handler)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()


class OwnedChild:
    """A child process the launcher owns (see the module docstring), output copied to a log.

    Args:
        name: how messages name it (``gcs-planner``, ``sim-vehicle``).
        args: its argument vector.
        log_path: its standard output and error, line by line (overwritten).
        env: its environment (default: this process's).
        ready_prefixes: an output line starting with one of these marks it ready.
        on_line: called with every output line (from the reader thread), e.g. to echo some.
    """

    def __init__(self, name: str, args: Sequence[str], log_path: Path, *, env: dict[str, str] | None = None,
                 ready_prefixes: tuple[str, ...] = ("ready",),
                 on_line: Callable[[str], None] | None = None) -> None:
        self.name = name
        self.args = list(args)
        self.log_path = Path(log_path)
        self.lines: list[str] = []
        self._ready_prefixes = ready_prefixes
        self._on_line = on_line
        self._ready = threading.Event()
        #: ``time.monotonic()`` when the ready line was read (None before).
        self.ready_at: float | None = None
        parent = os.getpid()
        self.p = subprocess.Popen(self.args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, bufsize=1, env=env,
                                  start_new_session=True, preexec_fn=lambda: die_with_parent(parent))
        self._t = threading.Thread(target=self._pump, name=f"{name}-output", daemon=True)
        self._t.start()

    @property
    def pid(self) -> int:
        """Its process id (also its process group id: it leads its own session)."""
        return self.p.pid

    @property
    def running(self) -> bool:
        """True while the process runs."""
        return self.p.poll() is None

    def _pump(self) -> None:
        assert self.p.stdout is not None
        with open(self.log_path, "w", encoding="utf-8") as fh:
            for raw in self.p.stdout:
                fh.write(raw)
                fh.flush()
                line = raw.rstrip("\n")
                self.lines.append(line)
                if line.startswith(self._ready_prefixes) and not self._ready.is_set():
                    self.ready_at = time.monotonic()
                    self._ready.set()
                if self._on_line is not None:
                    self._on_line(line)
        self._ready.set()

    def wait_ready(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Wait until it printed a ready line; False if it ended, timed out or ``stop`` was set."""
        deadline = time.monotonic() + timeout_s
        while not self._ready.wait(0.1):
            if (stop is not None and stop.is_set()) or time.monotonic() > deadline or self.p.poll() is not None:
                return False
        return self.running and not (stop is not None and stop.is_set())

    def wait(self, stop: threading.Event | None = None, poll_s: float = 0.2) -> int | None:
        """Wait until it ends (its status) or ``stop`` is set (None)."""
        while True:
            code = self.p.poll()
            if code is not None:
                return code
            if stop is not None and stop.wait(poll_s):
                return None
            if stop is None:
                time.sleep(poll_s)

    def stop(self, sig: signal.Signals = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        """Send ``sig`` to the child, wait ``timeout_s``, then SIGKILL its group; its status.

        Only the child itself gets ``sig`` (it stops its own helpers, e.g. the ground station's
        planner worker); members of its process group still there once it ended are killed.
        Idempotent: on a child that already ended it only sweeps the group and joins the
        output reader.
        """
        if self.p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.p.send_signal(sig)
            try:
                self.p.wait(timeout_s)
            except subprocess.TimeoutExpired:
                print(f"  {self.name} (pid {self.pid}) did not stop within {timeout_s:g} s of "
                      f"{sig.name}: killed", file=sys.stderr, flush=True)
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(self.pid, signal.SIGKILL)
                self.p.wait()
        if group_alive(self.pid):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pid, signal.SIGKILL)
        self._t.join(5)
        return self.p.returncode
