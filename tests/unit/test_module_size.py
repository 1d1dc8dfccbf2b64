"""One idea per module: no module of the four packages grows past ~450 lines.

One test for the whole code base (the ground station, the simulator, the wire and the shared
world), so that a module that outgrows its idea is split, not waved through package by package.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.paths import REPO

PACKAGES = ("gcs_planner", "sim_vehicle", "protocol", "uavworld")
MAX_LINES = 450

MODULES = sorted(p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py"))


def test_every_package_is_checked() -> None:
    assert {p.relative_to(REPO).parts[0] for p in MODULES} == set(PACKAGES)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(REPO)))
def test_module_stays_small(path: Path) -> None:
    n = sum(1 for _ in path.open(encoding="utf-8"))
    assert n <= MAX_LINES, f"{path.relative_to(REPO)} has {n} lines (> {MAX_LINES}): split it by concept"
