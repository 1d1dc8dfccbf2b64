"""Obstacle rows (lost or piloted vehicles the planner only avoids) are not logged as plans."""

from __future__ import annotations

import numpy as np

from gcs_planner.adapters.rerun_log import RerunLogger
from gcs_planner.contract import Decision, UavObs
from gcs_planner.planning.fleet_state import is_obstacle


def _uav(sysid: int, east: float, tan_fov: float) -> UavObs:
    return UavObs(sysid=sysid, east=east, north=0.0, alt_m=200.0, yaw_rad=0.0, roll_rad=0.0,
                  airspeed_mps=30.0, roll_limit_rad=0.78, tan_fov=tan_fov)


def test_obstacle_rows_are_not_logged_as_plans(tmp_path) -> None:
    from rerun.chunk import RrdReader

    uavs = [_uav(1, 0.0, 1.0), _uav(1200, 300.0, 1e-9)]
    assert [is_obstacle(u) for u in uavs] == [False, True]
    L = 5
    paths = np.stack([np.column_stack([np.arange(L) * 30.0 + u.east, np.zeros(L)]) for u in uavs])
    d = Decision(t_s=1.0, sysids=(1, 1200), roll_cmd=np.zeros(2), plan=np.zeros((2, L)),
                 predicted_paths=paths, target_pred=np.zeros((L, 2)), target_cov=np.tile(np.eye(2), (L, 1, 1)),
                 target_est=np.zeros(6), target_est_cov=np.eye(6), cost=-10.0, nfev=100)
    out = tmp_path / "p.rrd"
    log = RerunLogger.from_specs([f"save={out}"], "test-obstacles", app="planner")
    log.log_uavs(1.0, uavs[:1])
    log.log_decision(d, uavs)
    log.close()
    paths_logged = set(RrdReader(str(out)).store().schema().entity_paths())
    assert "/world/uav/1/plan" in paths_logged
    assert not any("1200" in p for p in paths_logged)


def test_a_search_decision_shows_the_belief_and_the_goals(tmp_path) -> None:
    """The search's richest cells and goals are logged under /world/search while it searches."""
    from rerun.chunk import RrdReader

    from gcs_planner.planning.methods import default_config, make_planner
    from uavworld.map import load_map

    city = load_map("urban1")
    cx, cy = city.area.center
    uavs = [UavObs(s, cx + 200.0 * s, cy, 200.0, 0.0, 0.0, 30.0, 0.78, city.sensor.tan_fov) for s in (1, 2)]
    planner = make_planner("cro", city, np.random.default_rng(0), default_config("cro", city))
    d = planner.decide(0.0, uavs, [])
    assert d.info["search"] and d.info["search_cells"].shape[1] == 3 and d.info["search_goals"].shape == (2, 2)
    out = tmp_path / "s.rrd"
    log = RerunLogger.from_specs([f"save={out}"], "test-search", app="planner")
    log.log_uavs(0.0, uavs)
    log.log_decision(d, uavs)
    log.close()
    logged = set(RrdReader(str(out)).store().schema().entity_paths())
    assert {"/world/search/belief", "/world/search/goals"} <= logged
