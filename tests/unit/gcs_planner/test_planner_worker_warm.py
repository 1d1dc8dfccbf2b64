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


async def test_set_overrides_reach_the_planner_and_a_bad_key_is_refused_before_the_run() -> None:
    host = PlannerWorker("thread")
    try:
        sets = (("horizon_steps", "8"), ("cost.w_ac", "50"))
        assert host.check_config("cro", CITY, 300, sets) == ""
        err = host.check_config("cro", CITY, 300, (("horizon_stepz", "8"),))
        assert "horizon_stepz" in err
        assert "horizon_steps" in host.check_config("cro", CITY, 300, (("horizon_steps", "eight"),))
        host.start_warm_up("cro", CITY, 5, 300, sets)
        assert await host.warm_up("cro", CITY, 300, sets) > 0
        info = await host.build("cro", CITY, 5, 300, None, sets)
        assert "built during the warm-up" in info and "horizon_steps=8" in info
        for k in range(4):  # the search, then tracking on the fix of k = 2, 3
            d, _ = await host.decide(float(k), _uavs(), _fixes(k))
        assert d.plan.shape == (3, 8)  # the horizon of --set horizon_steps=8
        fresh = _make("cro", CITY, 5, 300, None, sets)
        assert fresh.config.horizon_steps == 8 and fresh.config.cost.w_ac == 50.0
        # other settings: the warm-up's planner is not taken
        assert "built now" in await host.build("cro", CITY, 5, 300, None, (("horizon_steps", "6"),))
    finally:
        host.shutdown()


def test_gcs_planner_refuses_an_unknown_set_key_with_exit_2(capsys) -> None:
    from gcs_planner.__main__ import main

    rc = main(["--scenario", "urban1", "--fleet", "1", "--planner-executor", "thread", "--set", "horizon_stepz=8"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "error: --set" in err and "horizon_stepz" in err
    assert main(["--scenario", "urban1", "--fleet", "1", "--planner-executor", "thread", "--set", "nokey"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
