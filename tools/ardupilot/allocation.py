"""SITL instance numbers: the ports instance N binds, and leasing a free N across processes.

ArduPilot SITL started with ``-I N`` moves every port by 10 N (its ``--help``). With cotrack's
command line (``--serial0 tcp:0``, the built-in ``plane`` physics), a running instance listens
on, all interfaces (``0.0.0.0``):

- TCP 5760 + 10 N: SERIAL0 (unused by cotrack; it no longer blocks the boot);
- TCP 5762 + 10 N: SERIAL1, the ground station's (or the simulator bridge's) port;
- TCP 5763 + 10 N: SERIAL2, the take-off sequence's, then MAVProxy's or any observer's;
- UDP 5501 + 10 N: SITL's RC input.

(``ss -ltnup`` while one ran; ``docs/ardupilot.md``.) A SITL whose port is taken exits with
"bind failed" (``libraries/AP_HAL_SITL/UARTDriver.cpp``), so an instance number is only usable
when all four are free.

Leasing (:func:`lease_instance`): for N = first, first + 1, ... the launcher takes an exclusive
``flock`` on ``<temp dir>/cotrack-arduplane/I<N>.lock`` without waiting, then checks that the
four ports bind. The lock is held for as long as the instance runs (released by
:meth:`InstanceLease.release`, or by the kernel when the launcher dies, however it dies), so
two launchers (parallel demos, campaign workers, test processes) never pick the same N even
before its SITL has bound anything, and the port check keeps clear of anything else on the
machine (a user's own SITL, MAVProxy).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

__all__ = ["MAX_INSTANCE", "InstanceLease", "InstancePorts", "NoFreeInstanceError", "lease_instance",
           "lock_directory", "ports_free"]

#: TCP port of SERIAL0 of instance 0 (SITL's base port).
BASE_TCP_PORT = 5760
#: UDP port of SITL's RC input for instance 0.
BASE_RC_IN_PORT = 5501
#: The highest instance number leased: its ports stay below the range cotrack's other tools
#: pick loopback ports from (:data:`tools.ports.PORT_RANGE`, from 20000).
MAX_INSTANCE = 1400


@dataclass(frozen=True)
class InstancePorts:
    """The ports of SITL instance ``instance`` (see the module docstring)."""

    instance: int

    def __post_init__(self) -> None:
        if not 0 <= self.instance <= MAX_INSTANCE:
            raise ValueError(f"SITL instance must be in 0..{MAX_INSTANCE}, got {self.instance}")

    @property
    def serial0(self) -> int:
        """TCP port of SERIAL0."""
        return BASE_TCP_PORT + 10 * self.instance

    @property
    def serial1(self) -> int:
        """TCP port of SERIAL1 (the ground station's)."""
        return BASE_TCP_PORT + 2 + 10 * self.instance

    @property
    def serial2(self) -> int:
        """TCP port of SERIAL2 (take-off, then MAVProxy)."""
        return BASE_TCP_PORT + 3 + 10 * self.instance

    @property
    def rc_in(self) -> int:
        """UDP port of the RC input."""
        return BASE_RC_IN_PORT + 10 * self.instance

    @property
    def tcp(self) -> tuple[int, int, int]:
        """The TCP ports: SERIAL0, SERIAL1, SERIAL2."""
        return self.serial0, self.serial1, self.serial2

    @property
    def udp(self) -> tuple[int]:
        """The UDP ports: the RC input."""
        return (self.rc_in,)


def ports_free(ports: InstancePorts) -> bool:
    """True when every port of ``ports`` binds on all interfaces as SITL binds them.

    TCP is probed with ``SO_REUSEADDR`` set, as SITL sets it, so connections of a stopped
    instance lingering in TIME_WAIT do not make its number look taken.
    """
    probes = [(socket.SOCK_STREAM, p) for p in ports.tcp] + [(socket.SOCK_DGRAM, p) for p in ports.udp]
    with contextlib.ExitStack() as held:  # every probe stays bound until all are checked
        for kind, port in probes:
            s = held.enter_context(socket.socket(socket.AF_INET, kind))
            if kind == socket.SOCK_STREAM:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(("0.0.0.0", port))
            except OSError:
                return False
    return True


def lock_directory() -> Path:
    """``<system temp dir>/cotrack-arduplane``: the instance lock files (shared by all users)."""
    return Path(tempfile.gettempdir()) / "cotrack-arduplane"


class NoFreeInstanceError(RuntimeError):
    """Every instance number in the range is leased or has a port taken."""


class InstanceLease:
    """An exclusive claim on one SITL instance number, held until :meth:`release`.

    Made by :func:`lease_instance`; usable as a context manager. ``fd`` is the locked file's
    descriptor (not inherited by child processes).
    """

    def __init__(self, ports: InstancePorts, lock_path: Path, fd: int) -> None:
        self.ports = ports
        self.lock_path = lock_path
        self._fd: int | None = fd

    @property
    def instance(self) -> int:
        """The instance number (``-I``)."""
        return self.ports.instance

    @property
    def held(self) -> bool:
        """True until :meth:`release`."""
        return self._fd is not None

    def release(self) -> None:
        """Give the number back (idempotent)."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            try:
                fcntl.flock(fd, fcntl.LOCK_UN)
            finally:
                os.close(fd)

    def __enter__(self) -> InstanceLease:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"InstanceLease(instance={self.instance}, held={self.held})"


def _try_lock(path: Path) -> int | None:
    """The descriptor of ``path`` locked exclusively, or None when someone holds it."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except PermissionError:  # another user's lock file: a read-only descriptor locks as well
        fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return None
        raise
    return fd


def lease_instance(first: int = 0, last: int = MAX_INSTANCE, *, lock_dir: Path | None = None,
                   check_ports: Callable[[InstancePorts], bool] = ports_free) -> InstanceLease:
    """Lease the lowest free SITL instance number in ``first..last``.

    Args:
        first: the lowest number to try.
        last: the highest number to try (inclusive).
        lock_dir: where the lock files are (default :func:`lock_directory`).
        check_ports: ``check_ports(ports) -> bool``, whether an instance's ports are free.

    Raises:
        NoFreeInstanceError: none in the range is free.
    """
    directory = lock_directory() if lock_dir is None else Path(lock_dir)
    directory.mkdir(parents=True, exist_ok=True)
    try:  # world-writable and sticky, like the temp dir itself: every user's launchers share it
        os.chmod(directory, 0o1777)
    except PermissionError:
        pass
    for n in range(first, last + 1):
        path = directory / f"I{n}.lock"
        fd = _try_lock(path)
        if fd is None:
            continue
        ports = InstancePorts(n)
        if check_ports(ports):
            return InstanceLease(ports, path, fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
    raise NoFreeInstanceError(f"no free ArduPlane SITL instance in {first}..{last} "
                              f"(lock files in {directory}, ports 5760+10N..)")
