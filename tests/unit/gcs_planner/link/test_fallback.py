"""ArduPlane's fallback point (DO_REPOSITION to where the plan is going): prediction, command, schedule."""

from __future__ import annotations

import math

import pytest

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.link.config import LinkConfig
from gcs_planner.link.fallback import FallbackStream, apart, fallback_point, reposition_command
from gcs_planner.link.state import LinkState
from gcs_planner.link.vehicle_link import VehicleLink
from protocol.arduplane import GUIDED_TIMEOUT_S
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink

ORIGIN = GeoOrigin(48.0, 11.0, 500.0)


def _track(yaw_deg: float = 90.0, roll_deg: float = 0.0):
    fleet = KnownFleet(ORIGIN)
    tr = fleet.track(1)
    tr.airspeed_mps, tr.roll_limit_rad, tr.tan_fov = 30.0, math.radians(45.0), 1.0
    tr.pos_t_s = tr.att_t_s = 10.0
    tr.east, tr.north, tr.alt_m = 100.0, 200.0, 150.0
    tr.yaw_rad, tr.roll_rad = math.radians(yaw_deg), math.radians(roll_deg)
    return fleet, tr


def test_straight_plan_points_ahead_by_the_lead():
    _, tr = _track(yaw_deg=90.0)  # east
    e, n = fallback_point(tr, 10.0, GUIDED_TIMEOUT_S, lambda t: 0.0)
    assert e == pytest.approx(100.0 + 30.0 * 3.0, abs=0.5) and n == pytest.approx(200.0, abs=0.5)
    # from the report's time: a report 0.5 s old is carried on to now + lead
    e2, _ = fallback_point(tr, 10.5, GUIDED_TIMEOUT_S, lambda t: None)
    assert e2 == pytest.approx(100.0 + 30.0 * 3.5, abs=0.5)


def test_a_planned_turn_bends_the_point():
    _, tr = _track(yaw_deg=0.0)  # north
    e, n = fallback_point(tr, 10.0, 3.0, lambda t: math.radians(30.0))  # right turn (positive roll)
    r = 30.0**2 / (9.81 * math.tan(math.radians(30.0)))  # coordinated turn radius (roll at once: no tau read)
    ang = 30.0 * 3.0 / r
    assert e == pytest.approx(100.0 + r * (1 - math.cos(ang)), rel=0.03)
    assert n == pytest.approx(200.0 + r * math.sin(ang), rel=0.03)


def test_unknown_vehicle_gives_no_point():
    fleet = KnownFleet(ORIGIN)
    assert fallback_point(fleet.track(2), 0.0, 3.0, lambda t: 0.0) is None


def test_the_command_is_a_guided_only_reposition_at_the_engaged_altitude():
    msg = reposition_command(3, 1, ORIGIN, 100.0, -50.0, 180.0)
    assert msg.get_type() == "COMMAND_INT" and msg.command == mavlink.MAV_CMD_DO_REPOSITION
    assert (msg.target_system, msg.target_component, msg.frame) == (3, 1, mavlink.MAV_FRAME_GLOBAL)
    assert (msg.param1, msg.param2, msg.param3, msg.param4) == (-1.0, 0.0, 0.0, 0.0)  # no mode change, radius kept
    e, n, u = ORIGIN.geodetic_to_enu(msg.x * 1e-7, msg.y * 1e-7, msg.z)
    assert float(e) == pytest.approx(100.0, abs=0.02) and float(n) == pytest.approx(-50.0, abs=0.02)
    assert float(u) == pytest.approx(180.0, abs=0.01) and msg.z == pytest.approx(680.0, abs=0.01)


def test_the_schedule_is_in_sim_time_and_restarts():
    fs = FallbackStream()
    assert fs.due(5.0, 2.0)
    fs.sent(5.0, (1.0, 2.0))
    assert not fs.due(6.9, 2.0) and fs.due(7.0, 2.0)
    assert fs.due(1.0, 2.0)  # the vehicle's clock went back: a restarted autopilot
    fs.restart()
    assert fs.due(5.1, 2.0)
    fs.on_ack(mavlink.MAV_RESULT_ACCEPTED)
    fs.on_ack(mavlink.MAV_RESULT_FAILED)
    assert fs.as_dict()["acks"] == {"MAV_RESULT_ACCEPTED": 1, "MAV_RESULT_FAILED": 1}


def test_the_link_sends_it_periodically():
    fleet, tr = _track()
    lk = VehicleLink("udp:127.0.0.1:9", fleet, config=LinkConfig(reposition_period_s=2.0))
    sent = []
    lk.send = sent.append  # type: ignore[method-assign]
    lk.sysid, lk.state = 1, LinkState.ACTIVE
    tr.clock.update(10.0, 0.0)
    tr.clock.pinned = 10.0
    assert not lk._send_fallback()  # no plan yet: the vehicle loiters at its GUIDED point anyway
    lk.set_plan(10.0, 1.0, [0.0] * 5)
    assert lk._send_fallback() and not lk._send_fallback()
    tr.clock.pinned = 12.0
    assert lk._send_fallback()
    cmds = [m for m in sent if m.get_type() == "COMMAND_INT"]
    assert len(cmds) == 2 and lk.fallback.sent_count == 2
    lk.cfg = LinkConfig(lockstep=True)
    tr.clock.pinned = 20.0
    assert not lk._send_fallback()  # never in lockstep (cotrack's own simulator, paced)


def test_fallback_points_at_one_height_are_kept_two_radii_and_the_margin_apart():
    need = 2 * 150.0 + 50.0
    assert apart((0.0, 0.0), 200.0, [], 150.0, 50.0) == (0.0, 0.0)
    e, n = apart((100.0, 0.0), 200.0, [(0.0, 0.0, 200.0)], 150.0, 50.0)
    assert (e, n) == pytest.approx((need, 0.0))  # pushed straight away from the other
    assert apart((100.0, 0.0), 200.0, [(0.0, 0.0, 250.0)], 150.0, 50.0) == (100.0, 0.0)  # another layer
    assert apart((0.0, 0.0), 200.0, [(0.0, 0.0, 200.0)], 150.0, 50.0) == pytest.approx((need, 0.0))  # coincident
    # three vehicles: the third is moved clear of both others
    others = [(0.0, 0.0, 200.0), (need, 0.0, 200.0)]
    p = apart((need / 2, 10.0), 200.0, others, 150.0, 50.0)
    assert all(math.dist(p, o[:2]) >= need - 1e-6 for o in others)


def _two_links(cfg: LinkConfig, sent: list):
    """Two ACTIVE links with straight plans, vehicle 2 flying 40 m beside vehicle 1 the same way."""
    fleet, tr = _track()
    tr2 = fleet.track(2)
    for attr in ("airspeed_mps", "roll_limit_rad", "tan_fov", "pos_t_s", "att_t_s", "east", "north", "alt_m",
                 "yaw_rad", "roll_rad"):
        setattr(tr2, attr, getattr(tr, attr))
    tr2.east += 40.0
    links = []
    for sysid, t in ((1, tr), (2, tr2)):
        lk = VehicleLink("udp:127.0.0.1:9", fleet, config=cfg)
        lk.send = sent.append  # type: ignore[method-assign]
        lk.sysid, lk.state, lk.engaged_up_m = sysid, LinkState.ACTIVE, 150.0
        t.clock.update(10.0, 0.0)
        t.clock.pinned = 10.0
        lk.set_plan(10.0, 1.0, [0.0] * 5)
        links.append(lk)
    return fleet, tr, links


def test_the_links_keep_their_fallback_points_apart():
    fleet, tr, links = _two_links(LinkConfig(reposition_period_s=2.0), [])
    assert links[0]._send_fallback() and links[1]._send_fallback()
    p1, p2 = fleet.fallback_points[1], fleet.fallback_points[2]
    assert math.dist(p1[:2], p2[:2]) == pytest.approx(2 * tr.loiter_radius_m + 50.0)
    assert links[1].fallback.moved_apart == 1 and links[0].fallback.moved_apart == 0


def test_hand_back_points_one_layer_apart_are_kept_apart_on_the_ground_too():
    # cotrack's simulator holds its height whatever DO_REPOSITION says: two vehicles handed back
    # 40 m beside each other, one layer apart, loitered through each other (39.7 m, two-terminal
    # urban1 with wind, after the ground station's run)
    sent: list = []
    _, tr, links = _two_links(LinkConfig(), sent)
    p1, p2 = links[0].hand_back(0.0), links[1].hand_back(50.0)
    assert p1 is not None and p2 is not None
    assert math.dist(p1, p2) >= 2 * tr.loiter_radius_m + 50.0 - 1e-6  # apart on the ground
    ups = [float(ORIGIN.geodetic_to_enu(c.x * 1e-7, c.y * 1e-7, c.z)[2]) for c in sent]
    assert ups == pytest.approx([150.0, 200.0], abs=0.01)  # and still one layer apart


def test_the_hand_back_sends_the_plan_point_one_layer_up_and_only_to_an_active_planned_vehicle():
    fleet, tr = _track()
    lk = VehicleLink("udp:127.0.0.1:9", fleet, config=LinkConfig())
    sent = []
    lk.send = sent.append  # type: ignore[method-assign]
    lk.sysid, lk.state, lk.engaged_up_m = 1, LinkState.ACTIVE, 150.0
    tr.clock.update(10.0, 0.0)
    tr.clock.pinned = 10.0
    assert lk.hand_back(50.0) is None and sent == []  # no plan: nothing to hand back
    lk.set_plan(10.0, 1.0, [0.0] * 5)
    point = lk.hand_back(50.0)
    assert point == pytest.approx(fallback_point(tr, 10.0, GUIDED_TIMEOUT_S, lambda t: 0.0), abs=0.5)
    (cmd,) = sent
    assert cmd.command == mavlink.MAV_CMD_DO_REPOSITION and cmd.param2 == 0.0
    _, _, up = ORIGIN.geodetic_to_enu(cmd.x * 1e-7, cmd.y * 1e-7, cmd.z)
    assert float(up) == pytest.approx(200.0, abs=0.01)  # engaged 150 m + one 50 m layer
    lk.state = LinkState.LOST
    assert lk.hand_back(0.0) is None
    lk.state, lk.cfg = LinkState.ACTIVE, LinkConfig(lockstep=True)
    assert lk.hand_back(0.0) is None and len(sent) == 1


def test_the_station_hands_back_its_active_vehicles_in_layers(monkeypatch):
    from gcs_planner.app import GroundStation

    class _Link:
        def __init__(self, sysid, active):
            self.sysid, self.name, self.active, self.layers = sysid, f"uav{sysid}", active, []

        def hand_back(self, layer):
            if not self.active:
                return None
            self.layers.append(layer)
            return (0.0, 0.0)

    links = [_Link(3, True), _Link(1, True), _Link(2, False)]
    gs = GroundStation.__new__(GroundStation)
    gs.cfg = type("C", (), {"link": LinkConfig(handback_layer_m=40.0)})()
    gs.links = links
    gs._hand_back()
    assert [lk.layers for lk in links] == [[40.0], [0.0], []]  # by system id; a vehicle not handed back takes no layer
