"""sim_vehicle.bridge.router: by target system/component, never back, no loops."""

from __future__ import annotations

from protocol.mavlink_codec import MavlinkCodec, mavlink
from sim_vehicle.bridge.router import AUTOPILOT, CAMERA, Router

GCS_A, GCS_B = ("127.0.0.1", 5000), ("127.0.0.1", 5001)
LINKS = [AUTOPILOT, CAMERA, GCS_A, GCS_B]


def frame(sysid: int, compid: int, msg):
    """``msg`` as it arrives: encoded by (sysid, compid) and parsed back."""
    (out,) = MavlinkCodec(255, 190).parse(MavlinkCodec(sysid, compid).encode(msg))
    return out


def heartbeat(sysid: int, compid: int):
    return frame(sysid, compid, mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3))


def command(src: tuple[int, int], target: tuple[int, int]):
    return frame(*src, mavlink.MAVLink_command_long_message(*target, 512, 0, 0, 0, 0, 0, 0, 0, 0))


def ack(src: tuple[int, int], target: tuple[int, int]):
    return frame(*src, mavlink.MAVLink_command_ack_message(512, 0, 0, 0, *target))


def learnt() -> Router:
    r = Router()
    r.route(heartbeat(1, 1), AUTOPILOT, LINKS)
    r.route(heartbeat(1, 100), CAMERA, LINKS)
    r.route(heartbeat(255, 190), GCS_A, LINKS)
    r.route(heartbeat(255, 230), GCS_B, LINKS)
    return r


def test_broadcasts_go_everywhere_but_back() -> None:
    r = Router()
    assert r.route(heartbeat(1, 1), AUTOPILOT, LINKS) == [CAMERA, GCS_A, GCS_B]
    assert r.route(heartbeat(255, 190), GCS_A, LINKS) == [AUTOPILOT, CAMERA, GCS_B]
    assert r.heard(AUTOPILOT) == [(1, 1)] and r.heard(GCS_A) == [(255, 190)]


def test_targeted_frames_go_only_where_their_target_was_heard() -> None:
    r = learnt()
    assert r.route(command((255, 190), (1, 1)), GCS_A, LINKS) == [AUTOPILOT]
    assert r.route(command((255, 190), (1, 100)), GCS_A, LINKS) == [CAMERA]
    assert r.route(command((255, 190), (1, 0)), GCS_A, LINKS) == [AUTOPILOT, CAMERA]  # the whole system
    assert r.route(ack((1, 1), (255, 190)), AUTOPILOT, LINKS) == [GCS_A]
    assert r.route(ack((1, 100), (255, 230)), CAMERA, LINKS) == [GCS_B]
    assert r.route(ack((1, 1), (255, 0)), AUTOPILOT, LINKS) == [GCS_A, GCS_B]
    assert r.counters.unroutable == 0
    # a target nobody has heard: nowhere (ArduPilot's rule), counted
    assert r.route(ack((1, 1), (254, 1)), AUTOPILOT, LINKS) == []
    assert r.route(command((255, 190), (1, 154)), GCS_A, LINKS) == []
    assert r.counters.unroutable == 2


def test_never_back_to_the_link_it_came_from() -> None:
    r = learnt()
    r.route(heartbeat(255, 190), GCS_B, LINKS)  # the same GCS identity on both links
    assert r.route(ack((1, 1), (255, 190)), AUTOPILOT, LINKS) == [GCS_A, GCS_B]
    assert r.route(command((255, 190), (255, 190)), GCS_A, LINKS) == [GCS_B]


def test_vehicle_side_identities_coming_back_from_a_ground_station_are_loops() -> None:
    r = learnt()
    fwd = r.counters.forwarded
    assert r.route(heartbeat(1, 1), GCS_A, LINKS) is None  # a reflector echoing the autopilot
    assert r.route(heartbeat(1, 100), GCS_B, LINKS) is None  # ... or our camera
    assert r.route(heartbeat(1, 100), AUTOPILOT, LINKS) is None  # the autopilot relaying our camera back
    assert r.counters.loops_dropped == 3 and r.counters.forwarded == fwd
    assert r.route(ack((1, 1), (255, 190)), AUTOPILOT, LINKS) == [GCS_A]  # the tables did not learn them


def test_a_forgotten_ground_station_is_no_longer_routed_to() -> None:
    r = learnt()
    r.forget(GCS_A)
    assert r.route(ack((1, 1), (255, 190)), AUTOPILOT, [AUTOPILOT, CAMERA, GCS_B]) == []
    assert r.heard(GCS_A) == []
