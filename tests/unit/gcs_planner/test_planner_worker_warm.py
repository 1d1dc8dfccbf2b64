"""The warm-up builds the run's planner ahead: its decisions are those of a planner built at the first decision."""

from __future__ import annotations

import math

import numpy as np

from gcs_planner.contract import TargetFix, UavObs
from gcs_planner.planner_worker import PlannerWorker, _make
from uavworld.map import load_map

CITY = load_map("urban1")


def _uavs() -> list[UavObs]:
    v = CITY.vehicle
    return [UavObs(i + 1, 300.0 + 90.0 * i, 400.0, v.altitude_m, 0.4 * i, 0.0, v.airspeed_mps,
                   math.radians(v.roll_limit_deg), CITY.sensor.tan_fov) for i in range(3)]


def _fixes(k: int) -> list[TargetFix]:
    return [TargetFix(1, float(k), np.array([350.0 + 12.0 * k, 420.0]), None, 5.0)] if k >= 2 else []


async def test_the_planner_built_in_the_warm_up_decides_as_a_fresh_one() -> None:
    host = PlannerWorker("thread")
    try:
        host.start_warm_up("cro", CITY, 5, 300)
        assert await host.warm_up("cro", CITY, 300) > 0
        assert {"warm_up_start", "planner_built", "warm_up_end"} <= set(host.warm_marks)
        info = await host.build("cro", CITY, 5, 300, None)
        assert "built during the warm-up" in info
        fresh = _make("cro", CITY, 5, 300, None)
        for k in range(5):  # the search (no fix), then tracking
            d_host, _ = await host.decide(float(k), _uavs(), _fixes(k))
            d_fresh = fresh.decide(float(k), _uavs(), _fixes(k))
            np.testing.assert_array_equal(d_host.roll_cmd, d_fresh.roll_cmd)
            assert d_host.nfev == d_fresh.nfev
        assert d_host.info.get("solve_cpu_s", -1.0) >= 0.0
        # another seed is not taken from the warm-up
        assert "built now" in await host.build("cro", CITY, 6, 300, None)
    finally:
        host.shutdown()
