"""Which processes a test's launcher started, and whether they are really gone (Linux /proc).

:func:`descendants` walks ``/proc/*/stat`` for the processes whose parent chain leads to a pid
(children, grandchildren: the ground station's planner worker and resource tracker, say), so a
test can record them while the launcher runs and check afterwards that none outlived it;
:func:`still_running` is the check (a zombie counts as gone, see
:func:`tests.helpers.arduplane.gone`).
"""

from __future__ import annotations

import os
import time

from tests.helpers.arduplane import gone

__all__ = ["descendants", "still_running"]


def _parents() -> dict[int, int]:
    parents = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", encoding="ascii", errors="replace") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError, IndexError):
            continue
        parents[int(name)] = int(fields[1])
    return parents


def descendants(pid: int) -> set[int]:
    """Every running process below ``pid`` in the process tree (not ``pid`` itself)."""
    parents = _parents()
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier and p not in found}
        found |= frontier
    return found


def still_running(pids: set[int], timeout_s: float = 10.0) -> set[int]:
    """The ``pids`` still running after up to ``timeout_s`` wall seconds (empty: all gone)."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = {p for p in pids if not gone(p)}
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.05)
