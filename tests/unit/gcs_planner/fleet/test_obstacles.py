"""A lost vehicle as an obstacle: its predicted ArduPlane GUIDED fallback and the cost's obstacle rows."""

from __future__ import annotations

import math

import numpy as np

from gcs_planner.contract import UavObs
from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.fleet.obstacles import OBSTACLE_ROLL_LIMIT_RAD, OBSTACLE_TAN_FOV
from gcs_planner.planning.cost import CostConfig, HorizonProblem
from gcs_planner.planning.cost_reference import terms_reference
from gcs_planner.planning.fleet_state import FleetState
from protocol.frames import GeoOrigin
from uavworld.dynamics import dubins_step
from uavworld.guidance import FleetNav, roll_commands


def _lost_fleet(radius_m: float = 150.0, timeout_s: float = 3.0, hold_roll: float = 0.2) -> KnownFleet:
    f = KnownFleet(GeoOrigin(47.0, 8.0, 488.0), 1.0)
    tr = f.track(2)
    tr.airspeed_mps, tr.roll_limit_rad, tr.tan_fov = 30.0, math.radians(45.0), 1.0
    tr.pos_t_s = tr.att_t_s = 40.0
    tr.east, tr.north, tr.yaw_rad, tr.roll_rad = 500.0, 500.0, 0.3, hold_roll
    tr.guided_timeout_s, tr.loiter_radius_m = timeout_s, radius_m
    tr.setpoints.extend([(39.8, hold_roll), (39.95, hold_roll), (41.0, -0.7)])  # 41.0: sent after the loss
    return f


def _sim_truth(radius_m: float, timeout_s: float, hold_roll: float, t_end: float, dt: float = 0.02):
    """The simulator's own laws (uavworld.guidance), roll following the command at once."""
    e, n, yaw = 500.0, 500.0, 0.3
    nav = FleetNav(1)
    t, out, centre = 40.0, [], None
    while t < t_end - 1e-9:
        if t <= 39.95 + timeout_s:
            nav.fixed_roll(0, hold_roll)
        elif centre is None:
            centre = (e, n)
            nav.loiter(0, e, n, radius_m)
        roll = float(roll_commands(nav, np.array([e]), np.array([n]), np.array([yaw]), np.array([30.0]),
                                   np.array([math.radians(45.0)]))[0])
        ee, nn, yy = dubins_step(e, n, yaw, roll, 30.0, dt)
        e, n, yaw = float(ee), float(nn), float(yy)
        t += dt
        out.append((t, e, n))
    return np.array(out), centre


def test_lost_path_holds_the_last_received_setpoint_then_loiters_where_it_was():
    for radius, timeout in ((150.0, 3.0), (-200.0, 6.0)):
        f = _lost_fleet(radius, timeout)
        times, st = f.lost_path(2, 60.0)
        truth, centre = _sim_truth(radius, timeout, 0.2, 100.0)
        # the hold: a constant 0.2 rad turn (the 41.0 setpoint was never received)
        k_hold = np.searchsorted(times, 39.95 + timeout) - 1
        assert np.allclose(st[1:k_hold, 3], 0.2)
        # the loiter: on a circle of |radius| around the point where the hold ended
        late = st[times > 40.0 + timeout + 30.0]
        d = np.hypot(late[:, 0] - centre[0], late[:, 1] - centre[1])
        assert np.all(np.abs(d - abs(radius)) < 0.05 * abs(radius)), (d.min(), d.max())
        # turning the right way (positive radius = clockwise: yaw increases)
        dyaw = np.diff(np.unwrap(late[:, 2]))
        assert np.all(dyaw > 0) if radius > 0 else np.all(dyaw < 0)
        # and close to the simulator's own fallback all along (same laws, coarser step)
        pos = f.lost_positions(2, truth[::50, 0], 60.0)
        err = np.hypot(pos[:, 0] - truth[::50, 1], pos[:, 1] - truth[::50, 2])
        assert err.max() < 10.0, err.max()


def test_lost_path_uses_arduplane_defaults_and_needs_parameters():
    f = _lost_fleet()
    tr = f.tracks[2]
    assert (tr.guided_timeout_s, tr.loiter_radius_m) == (3.0, 150.0)
    tr.airspeed_mps = None
    assert f.lost_path(2, 10.0) is None and f.lost_positions(2, np.array([41.0]), 10.0) is None


_ROLL_LIMIT = math.radians(45)


def _uav(sysid, e, n, yaw=0.0, roll=0.0, v=30.0, lim=_ROLL_LIMIT, tan_fov=1.0):
    return UavObs(sysid=sysid, east=e, north=n, alt_m=200.0, yaw_rad=yaw, roll_rad=roll, airspeed_mps=v,
                  roll_limit_rad=lim, tan_fov=tan_fov)


def test_obstacle_rows_enter_the_anti_collision_term_only_and_hold_their_roll():
    cfg = CostConfig()
    L, E = 5, cfg.terminal_hold_steps
    tgt = np.tile([[2000.0, 2000.0]], (L + E, 1))
    ob = _uav(9, 0.0, 150.0, yaw=math.pi / 2, roll=0.3, lim=0.3, tan_fov=OBSTACLE_TAN_FOV)
    base = HorizonProblem(FleetState.from_obs([_uav(1, 0.0, 0.0)]), tgt, np.zeros((0, 5)), 1.0, cfg)
    prob = HorizonProblem(FleetState.from_obs([_uav(1, 0.0, 0.0), ob]), tgt, np.zeros((0, 5)), 1.0, cfg)
    rng = np.random.default_rng(0)
    X1 = rng.uniform(-0.7, 0.7, (16, L))
    for Xob in (np.zeros((16, L)), rng.uniform(-0.3, 0.3, (16, L))):
        X = np.hstack([X1, Xob])
        t_base, t_ob = base.terms(X1), prob.terms(X)
        np.testing.assert_allclose(t_ob[:, [0, 2, 3]], t_base[:, [0, 2, 3]], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(terms_reference(prob, X), t_ob, rtol=1e-6, atol=1e-6)
        # the obstacle flies its own roll whatever its decision variables say
        P = prob.rollout(X)
        e, n, y = 0.0, 150.0, math.pi / 2
        for j in range(L + E):
            e, n, y = (float(a) for a in dubins_step(e, n, y, 0.3, 30.0, 1.0))
            np.testing.assert_allclose(P[:, 1, j, :2], np.broadcast_to([e, n], (16, 2)), atol=1e-6)
    # and it is there: flying head-on into it costs more than turning away
    ob = _uav(9, 0.0, 400.0, yaw=math.pi, roll=0.02, lim=OBSTACLE_ROLL_LIMIT_RAD, tan_fov=OBSTACLE_TAN_FOV)
    prob = HorizonProblem(FleetState.from_obs([_uav(1, 0.0, 0.0), ob]), tgt, np.zeros((0, 5)), 1.0, cfg)
    into, away = np.full((1, L), 0.0), np.full((1, L), 0.7)
    pad = np.zeros((1, L))
    d_into = prob.terms(np.hstack([into, pad]))[0, 1] - base.terms(into)[0, 1]
    d_away = prob.terms(np.hstack([away, pad]))[0, 1] - base.terms(away)[0, 1]
    assert d_into > 1.0 and d_into > 10 * d_away


def test_ground_station_turns_a_lost_vehicle_into_obstacle_rows_then_forgets_it():
    from gcs_planner.app import AppConfig, GroundStation
    from gcs_planner.fleet.obstacles import LOST_POINT_SYSID_BASE
    from gcs_planner.link.state import LinkState
    from protocol.arduplane import MODE_GUIDED

    gs = GroundStation(AppConfig(scenario="urban1", vehicles=("udp:127.0.0.1:9",), planner_executor="thread"))
    lk = gs.links[0]
    lk.sysid, lk.state = 2, LinkState.LOST
    src = _lost_fleet().tracks[2]
    tr = gs.fleet.track(2)
    for k in ("airspeed_mps", "roll_limit_rad", "tan_fov", "pos_t_s", "att_t_s", "east", "north", "yaw_rad",
              "roll_rad", "guided_timeout_s", "loiter_radius_m"):
        setattr(tr, k, getattr(src, k))
    tr.setpoints.extend(src.setpoints)
    tr.custom_mode = MODE_GUIDED
    # just after the loss: the hold ends and the spiral out follows within the horizon -> points
    rows = gs._obstacles(42.5)
    assert len(rows) == 5 and all(r.airspeed_mps < 0.01 and r.tan_fov < 1e-6 for r in rows)
    assert [r.sysid for r in rows] == [LOST_POINT_SYSID_BASE + 200 + k for k in range(5)]
    # in its steady loiter: one time-matched row on the circle (clockwise: positive roll)
    rows = gs._obstacles(90.0)
    assert len(rows) == 1 and rows[0].airspeed_mps == 30.0
    expect = math.atan(30.0**2 / (9.80665 * 150.0))
    assert abs(rows[0].roll_rad - expect) < 0.05
    # forgotten lost_forget_s after it was last heard (t = 40), and never predicted outside GUIDED
    assert gs._obstacles(40.0 + 60.5) == []
    tr.custom_mode = 12
    assert gs._obstacles(42.5) == []
    lk.state = LinkState.ACTIVE  # back: a normal vehicle again, no obstacle rows
    tr.custom_mode = MODE_GUIDED
    assert gs._obstacles(42.5) == []
