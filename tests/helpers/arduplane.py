"""ArduPlane SITL for the tests: the real binary (or one line on how to get it), and a stand-in.

:func:`arduplane_binary` is the one fixture that decides whether the ArduPlane tests run. It
looks at ``$ARDUPLANE``, then ``../shared/ardupilot/arduplane`` next to the repository (where
CI keeps it), then ``arduplane`` on the PATH. None found: the tests skip with one line saying how
to enable them, except under ``CI=true``, where a missing binary fails them. A ``$ARDUPLANE``
that is set but not executable always fails: it is a mistake, not an absence.

:func:`write_standin` writes a small program with ArduPlane SITL's command line that listens on
SERIAL1/SERIAL2 of its ``-I`` instance (or fails as SITL does on a taken port) and runs until
signalled: enough for the launcher's process handling, with no autopilot behind it.

:func:`launch`, :func:`until_ready`, :func:`vehicle_lines`: ``python -m tools.ardupilot`` as a
child process and its output lines; :func:`gone`, :func:`wait_gone`, :func:`refused`: whether
what it started is really gone.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.helpers.paths import REPO
from tools.ardupilot.binary import ENV_VAR, ArduPlaneNotFoundError, find_arduplane

__all__ = ["ENABLE_HINT", "SHARED_BINARY", "arduplane_binary", "find_test_binary", "gone", "launch", "refused",
           "skip_module_without_arduplane", "until_ready", "vehicle_lines", "wait_gone", "write_standin"]

#: Where CI (and these machines) keep the binary: next to the repository.
SHARED_BINARY = REPO.parent / "shared" / "ardupilot" / "arduplane"
#: The one line a skipped run prints.
ENABLE_HINT = f"ArduPlane SITL not found: set {ENV_VAR}=/path/to/arduplane to run these tests"


def find_test_binary() -> Path | None:
    """``$ARDUPLANE``, else the shared build, else ``arduplane`` on the PATH; None if none.

    Raises:
        ArduPlaneNotFoundError: ``$ARDUPLANE`` names something that is not an executable.
    """
    if os.environ.get(ENV_VAR):
        return find_arduplane()
    if SHARED_BINARY.is_file() and os.access(SHARED_BINARY, os.X_OK):
        return SHARED_BINARY.resolve()
    found = shutil.which("arduplane")
    return Path(found).resolve() if found else None


def _ci() -> bool:
    return os.environ.get("CI", "").lower() == "true"


@pytest.fixture(scope="session")
def arduplane_binary() -> Path:
    """The ArduPlane SITL binary; skips (fails under ``CI=true``) when there is none."""
    try:
        binary = find_test_binary()
    except ArduPlaneNotFoundError as exc:
        pytest.fail(str(exc))
    if binary is None:
        if _ci():
            pytest.fail(f"CI=true and {ENABLE_HINT}")
        pytest.skip(ENABLE_HINT)
    return binary


def skip_module_without_arduplane() -> None:
    """At a test module's top: skip it in one line when :func:`arduplane_binary` would skip."""
    try:
        missing = find_test_binary() is None
    except ArduPlaneNotFoundError:
        return  # the fixture fails each test with the reason
    if missing and not _ci():
        pytest.skip(ENABLE_HINT, allow_module_level=True)


_STANDIN = """\
#!{python}
import os, signal, socket, sys, time
args = sys.argv[1:]
n = int(args[args.index("-I") + 1])
print("argv", " ".join(args), flush=True)
if n == int(os.environ.get("STANDIN_FAIL_INSTANCE", "-1")):
    print(f"bind failed on port {{5762 + 10 * n}} - Address already in use", flush=True)
    sys.exit(1)
if os.environ.get("STANDIN_EXIT"):
    print("something else went wrong", flush=True)
    sys.exit(3)
socks = []
for port in (5762 + 10 * n, 5763 + 10 * n):
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("0.0.0.0", port))
    s.listen(5)
    socks.append(s)
if os.environ.get("STANDIN_IGNORE_TERM"):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
while True:
    time.sleep(0.1)
"""


def write_standin(path: Path) -> Path:
    """Write the stand-in SITL (see the module docstring) at ``path``, executable; returns it.

    Environment switches of the stand-in: ``STANDIN_FAIL_INSTANCE=N`` ("bind failed" on instance
    N), ``STANDIN_EXIT=1`` (exit 3 at once), ``STANDIN_IGNORE_TERM=1`` (ignore SIGTERM).
    """
    path.write_text(textwrap.dedent(_STANDIN).format(python=sys.executable))
    path.chmod(0o755)
    return path


# ------------------------------------------------------------------ the launcher as a process


def launch(binary: Path, run_dir: Path, *args: str, speedup: float = 8.0, ignore_sigint: bool = False,
           env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    """Start ``python -m tools.ardupilot`` with ``binary`` (stdout and stderr piped, text).

    Args:
        binary: the ``arduplane`` binary (or the stand-in).
        run_dir: its ``--run-dir``.
        args: more arguments (``--count``, ``--no-takeoff``, ...).
        speedup: ``--speedup``.
        ignore_sigint: start it with SIGINT ignored, as a non-interactive shell starts ``cmd &``.
        env: extra environment variables.
    """
    cmd = [sys.executable, "-m", "tools.ardupilot", "--scenario", "urban1", "--arduplane", str(binary),
           "--run-dir", str(run_dir), "--speedup", f"{speedup:g}", *args]

    def pre() -> None:
        if ignore_sigint:
            signal.signal(signal.SIGINT, signal.SIG_IGN)

    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO), **(env or {})}, preexec_fn=pre)


def until_ready(proc: subprocess.Popen[str]) -> list[str]:
    """The launcher's stdout lines up to and including ``ready ...`` (AssertionError if it ends first)."""
    assert proc.stdout is not None and proc.stderr is not None
    lines = []
    for line in proc.stdout:
        lines.append(line.rstrip("\n"))
        if line.startswith("ready "):
            return lines
    raise AssertionError(f"no ready line; stdout {lines}, stderr {proc.stderr.read()}")


def vehicle_lines(lines: list[str]) -> list[dict[str, str]]:
    """The ``key=value`` fields of the launcher's ``vehicle K ...`` lines."""
    return [dict(w.split("=", 1) for w in line.split()[2:]) for line in lines if line.startswith("vehicle ")]


def gone(pid: int) -> bool:
    """True when ``pid`` no longer runs (an orphan is a zombie until init reaps it)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def wait_gone(pid: int, timeout_s: float = 10.0) -> bool:
    """:func:`gone` once it is, or False after ``timeout_s`` wall seconds."""
    deadline = time.monotonic() + timeout_s
    while not gone(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    return gone(pid)


def refused(port: int) -> bool:
    """True when a TCP connection to 127.0.0.1:``port`` is refused (nothing listens)."""
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
    except ConnectionRefusedError:
        return True
    return False
