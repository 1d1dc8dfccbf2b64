"""One link's side of the ground-station lockstep: statuses, refusal texts, releases and ACKs."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import pytest

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.link.lockstep import (
    HeldSimulatorWatch,
    LinkLockstep,
    LockstepStatus,
    handshake_outcome,
)
from gcs_planner.link.requester import Requester
from protocol.frames import GeoOrigin
from protocol.lockstep import HELD_TEXT, LOCKSTEP_COMMAND, parse_release
from protocol.mavlink_codec import mavlink

URL = "udp:127.0.0.1:14560"


def _ack(result: int, ticks: int = 0, target: int = 255):
    return mavlink.MAVLink_command_ack_message(LOCKSTEP_COMMAND, result, 0, ticks, target, 190)


def test_the_status_values_are_the_strings_the_summary_shows():
    assert [s.value for s in LockstepStatus] == ["pending", "accepted", "denied", "unsupported", "no answer"]
    assert [s for s in LockstepStatus if s.refused] == [LockstepStatus.DENIED, LockstepStatus.UNSUPPORTED,
                                                        LockstepStatus.NO_ANSWER]


def test_the_handshake_outcome_follows_the_ack_result():
    assert handshake_outcome(_ack(mavlink.MAV_RESULT_ACCEPTED)) is LockstepStatus.ACCEPTED
    assert handshake_outcome(_ack(mavlink.MAV_RESULT_DENIED)) is LockstepStatus.DENIED
    assert handshake_outcome(_ack(mavlink.MAV_RESULT_UNSUPPORTED)) is LockstepStatus.UNSUPPORTED
    assert handshake_outcome(_ack(mavlink.MAV_RESULT_FAILED)) is LockstepStatus.UNSUPPORTED
    assert handshake_outcome(None) is LockstepStatus.NO_ANSWER


def test_refusal_texts_name_the_vehicle_and_the_fix():
    ls = LinkLockstep(lambda msg: None)
    for status in (LockstepStatus.PENDING, LockstepStatus.ACCEPTED):
        ls.status = status
        assert ls.refusal(1, URL) is None
    ls.status = LockstepStatus.DENIED
    assert ls.refusal(1, URL) == (f"vehicle 1 at {URL} is not in lockstep (start sim-vehicle with --lockstep, "
                                  "or run gcs-planner without --lockstep)")
    for status in (LockstepStatus.UNSUPPORTED, LockstepStatus.NO_ANSWER):
        ls.status = status
        assert ls.refusal(3, URL) == (f"vehicle 3 at {URL} does not speak cotrack's lockstep release "
                                      f"(MAV_CMD_USER_1): {status.value}")


def test_a_release_is_a_heartbeat_then_the_release_and_is_remembered():
    sent = []
    ls = LinkLockstep(sent.append)
    ls.release(2, 150, 3)
    assert [m.get_type() for m in sent] == ["HEARTBEAT", "COMMAND_LONG"]
    assert sent[0].type == mavlink.MAV_TYPE_GCS
    rel = parse_release(sent[1])
    assert rel is not None and (rel.ticks, sent[1].target_system) == (150, 2)
    assert ls.released_ticks == 150


async def test_only_accepted_acks_that_go_forward_move_the_acknowledged_horizon():
    ls = LinkLockstep(lambda msg: None)
    assert ls.acked_ticks == -1
    ls.on_ack(_ack(mavlink.MAV_RESULT_ACCEPTED, 50))
    ls.on_ack(_ack(mavlink.MAV_RESULT_ACCEPTED, 20))  # a late, older one
    ls.on_ack(_ack(mavlink.MAV_RESULT_DENIED, 90))
    assert ls.acked_ticks == 50
    assert await ls.wait_acked(50, 0.01)
    assert not await ls.wait_acked(100, 0.02)  # nothing came: the timeout says so
    waiter = asyncio.create_task(ls.wait_acked(100, 5.0))
    await asyncio.sleep(0)
    ls.on_ack(_ack(mavlink.MAV_RESULT_ACCEPTED, 100))
    assert await asyncio.wait_for(waiter, 5.0)


class _Simulator:
    """Answers every release of the handshake with ``result`` (None: stays silent)."""

    def __init__(self, result: int | None, ticks: int = 0) -> None:
        self.result, self.ticks = result, ticks
        self.releases: list[int] = []
        self.requests: Requester | None = None

    def send(self, msg) -> None:
        rel = parse_release(msg) if msg.get_type() == "COMMAND_LONG" else None
        if rel is None:
            return
        self.releases.append(rel.ticks)
        if self.result is not None:
            assert self.requests is not None
            asyncio.get_running_loop().call_soon(self.requests.feed, _ack(self.result, self.ticks))


@pytest.mark.parametrize(("result", "status"), [
    (mavlink.MAV_RESULT_ACCEPTED, LockstepStatus.ACCEPTED), (mavlink.MAV_RESULT_DENIED, LockstepStatus.DENIED),
    (mavlink.MAV_RESULT_UNSUPPORTED, LockstepStatus.UNSUPPORTED), (None, LockstepStatus.NO_ANSWER)])
async def test_the_handshake_leaves_pending_for_the_outcome_of_the_simulators_answer(result, status):
    sim = _Simulator(result)
    ls = LinkLockstep(sim.send)
    sim.requests = rq = Requester(sim.send, timeout_s=0.025, retries=10)
    assert ls.status is LockstepStatus.PENDING
    assert await ls.handshake(rq, timeout_s=0.1, sysid=1, url=URL) is status
    assert ls.status is status
    # the horizon already released (0 at start), re-sent every request timeout until answered,
    # for the handshake timeout in all (4 x 0.025 s), not the requester's 10 retries
    assert sim.releases == ([0] if result is not None else [0] * 4)


async def test_a_restarted_ground_station_learns_where_the_held_world_stands():
    sim = _Simulator(mavlink.MAV_RESULT_ACCEPTED, ticks=175)
    ls = LinkLockstep(sim.send)
    sim.requests = rq = Requester(sim.send, timeout_s=0.05, retries=3)
    ls.released_ticks = 0
    assert await ls.handshake(rq, timeout_s=0.2, sysid=1, url=URL) is LockstepStatus.ACCEPTED
    ls.on_ack(_ack(mavlink.MAV_RESULT_ACCEPTED, 175))  # the link feeds the same ACK to on_ack
    assert ls.acked_ticks == 175


def test_held_notices_are_counted_and_a_held_world_is_told_after_the_patience():
    ls = LinkLockstep(lambda msg: None)
    other = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, b"EKF ready")
    held = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_NOTICE, f"{HELD_TEXT} at t=0.00 s".encode())
    ls.on_statustext(other, "uav1")
    assert ls.held_notices == 0
    fleet = KnownFleet(GeoOrigin(47.0, 8.0, 400.0))
    fleet.on_time(1, 1000, 0.0)
    watch = HeldSimulatorWatch([SimpleNamespace(lockstep=ls)], fleet, wall_s=0.0)
    assert not watch.held(20.0, patience_s=10.0)  # no notice yet: a quiet world is not a held one
    ls.on_statustext(held, "uav1")
    ls.on_statustext(held, "uav1")
    assert ls.held_notices == 2
    fleet.on_time(1, 2000, 21.0)  # the sim time moved: the patience starts over
    assert not watch.held(25.0, patience_s=10.0)
    assert not watch.held(34.0, patience_s=10.0)
    assert watch.held(35.5, patience_s=10.0)
