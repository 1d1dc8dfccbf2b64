"""SimFleet lockstep without sockets: releases hold and advance the world, ACKs, outages, DENIED."""

from __future__ import annotations

import pytest

from protocol.lockstep import HELD_TEXT, LOCKSTEP_COMMAND, release_message
from protocol.mavlink_codec import MavlinkCodec, mavlink
from sim_vehicle.config import SimConfig
from sim_vehicle.fleet import SimFleet
from sim_vehicle.impairments import LinkOutage
from sim_vehicle.scenario import load_scenario
from tests.helpers.fleet import PEER, FakeTransport, wired_fleet


class Gs:
    """A ground station's codecs, one per vehicle link, over the fleet's fake transports."""

    def __init__(self, fleet: SimFleet, trs: list[FakeTransport]) -> None:
        self.fleet, self.trs = fleet, trs
        self.tx = [MavlinkCodec(255, 190) for _ in trs]
        self.rx = [MavlinkCodec(255, 190) for _ in trs]
        self.read = [0] * len(trs)

    def send(self, index: int, msg) -> None:
        self.fleet.on_datagram(index, self.tx[index].encode(msg), PEER)

    def release(self, index: int, ticks: int) -> None:
        self.send(index, release_message(index + 1, ticks))

    def new(self, index: int) -> list:
        """Messages vehicle ``index`` sent since the last call, in order."""
        tr = self.trs[index]
        out = [m for data in tr.sent[self.read[index]:] for m in self.rx[index].parse(data)]
        self.read[index] = len(tr.sent)
        return out


def acks(msgs: list) -> list:
    return [m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == LOCKSTEP_COMMAND]


def make(count: int = 3, **kw) -> tuple[SimFleet, Gs]:
    kw.setdefault("lockstep", True)
    fleet, trs = wired_fleet(SimConfig(scenario=load_scenario("urban1"), count=count, **kw))
    return fleet, Gs(fleet, trs)


def run_released(fleet: SimFleet, max_ticks: int = 100_000) -> int:
    """Tick while the lockstep gate allows, as the app loop does; returns the ticks run."""
    n = 0
    while fleet.ticks < fleet.lockstep_target():
        fleet.tick()
        n += 1
        assert n < max_ticks
    return n


def test_held_at_zero_until_released_and_the_handshake_is_acked_at_once() -> None:
    fleet, gs = make()
    assert fleet.lockstep_target() == 0 and run_released(fleet) == 0
    for i in range(3):
        gs.new(i)
        gs.release(i, 0)
        (ack,) = acks(gs.new(i))
        assert (ack.result, ack.result_param2, ack.progress) == (mavlink.MAV_RESULT_ACCEPTED, 0, 0)
        assert (ack.target_system, ack.target_component) == (255, 190)
        assert ack.get_srcSystem() == i + 1
    assert run_released(fleet) == 0 and fleet.world.t_s == 0.0
    # the vehicle never saw the release as a command
    assert all(v.counters.commands == 0 for v in fleet.vehicles)


def test_world_advances_to_the_release_and_acks_once_after_that_ticks_telemetry() -> None:
    fleet, gs = make()
    for i in range(3):
        gs.release(i, 50)
        gs.new(i)
    for _ in range(49):
        assert fleet.ticks < fleet.lockstep_target()
        fleet.tick()
    assert not any(acks(gs.new(i)) for i in range(3))
    assert run_released(fleet) == 1 and fleet.ticks == 50 and fleet.world.t_s == pytest.approx(1.0)
    for i in range(3):
        msgs = gs.new(i)  # what tick 50 sent
        (ack,) = acks(msgs)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.result_param2 == 50
        assert msgs[-1] is ack
    # held: no more ticks, no more ACKs
    assert run_released(fleet) == 0
    assert all(not acks(gs.new(i)) for i in range(3))
    assert fleet.gate.acks == [1, 1, 1] and fleet.gate.releases == [1, 1, 1]


def test_the_ack_follows_the_telemetry_of_its_tick() -> None:
    fleet, gs = make(count=1)
    gs.release(0, 50)
    gs.new(0)
    for _ in range(49):
        fleet.tick()
    assert not acks(gs.new(0))
    fleet.tick()
    msgs = gs.new(0)
    assert [m.get_type() for m in msgs][-1] == "COMMAND_ACK" and acks(msgs)[0].result_param2 == 50
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= {m.get_type() for m in msgs[:-1]}
    assert max(m.time_boot_ms for m in msgs if hasattr(m, "time_boot_ms")) == 1000


def test_world_stops_at_the_smallest_horizon_and_each_link_is_acked_at_its_own() -> None:
    fleet, gs = make()
    for i, h in enumerate((100, 100, 60)):
        gs.release(i, h)
    assert run_released(fleet) == 60
    got = [acks(gs.new(i)) for i in range(3)]
    assert [len(a) for a in got] == [0, 0, 1] and got[2][0].result_param2 == 60
    gs.release(2, 120)
    assert run_released(fleet) == 40 and fleet.ticks == 100
    got = [acks(gs.new(i)) for i in range(3)]
    assert [[a.result_param2 for a in x] for x in got] == [[100], [100], []]


def test_a_repeated_release_is_acked_once_and_an_old_one_at_once() -> None:
    fleet, gs = make(count=1)
    gs.release(0, 30)
    gs.release(0, 30)
    run_released(fleet)
    assert [a.result_param2 for a in acks(gs.new(0))] == [30]
    gs.release(0, 10)  # already passed: answered at once with the ticks reached
    assert [a.result_param2 for a in acks(gs.new(0))] == [30]
    assert fleet.lockstep_target() == 30


def test_a_vehicle_in_outage_does_not_hold_the_fleet_and_gets_no_ack() -> None:
    fleet, gs = make(link_outages=(LinkOutage(2, 0.0, 0.5),))
    for i in range(3):
        gs.release(i, 50)  # vehicle 2 is silent: its release is lost
    assert fleet.gate.releases == [1, 0, 1]
    assert run_released(fleet) == 50
    assert [len(acks(gs.new(i))) for i in range(3)] == [1, 0, 1]
    # back after the outage with a stale horizon (0 < 50): it does not hold the fleet either
    gs.release(0, 100)
    gs.release(2, 100)
    assert run_released(fleet) == 50
    gs.release(1, 150)
    gs.release(0, 200)
    gs.release(2, 200)
    assert run_released(fleet) == 50 and fleet.ticks == 150
    assert [a.result_param2 for a in acks(gs.new(1))] == [150]


def test_an_outage_starting_mid_span_lets_the_others_go_on() -> None:
    fleet, gs = make(count=2, link_outages=(LinkOutage(1, 0.4, 10.0),))
    gs.release(0, 10)
    gs.release(1, 100)
    assert run_released(fleet) == 10
    assert [len(acks(gs.new(i))) for i in range(2)] == [1, 0]
    # vehicle 1 goes silent at t = 0.4 s (tick 20) with horizon 30: from there on vehicle 2's
    # horizon rules, and vehicle 1's ACK of 30, reached while silent, is lost
    gs.release(0, 30)
    assert run_released(fleet) == 90 and fleet.ticks == 100
    assert [[a.result_param2 for a in acks(gs.new(i))] for i in range(2)] == [[], [100]]
    assert fleet.gate.acks_lost == [1, 0]


def test_a_fleet_not_in_lockstep_denies_a_release() -> None:
    fleet, gs = make(count=1, lockstep=False)
    gs.new(0)
    gs.release(0, 50)
    (ack,) = acks(gs.new(0))
    assert (ack.result, ack.result_param2) == (mavlink.MAV_RESULT_DENIED, 0)
    assert fleet.vehicles[0].counters.commands == 0
    assert fleet.counters(0)["releases_denied"] == 1
    # a MAV_CMD_USER_1 without the magic is an ordinary (unsupported) command
    gs.send(0, mavlink.MAVLink_command_long_message(1, 1, LOCKSTEP_COMMAND, 0, 50, 0, 0, 0, 0, 0, 0))
    (ack,) = acks(gs.new(0))
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_held_notice_is_a_heartbeat_and_a_notice_statustext() -> None:
    fleet, gs = make(count=2)
    for i in range(2):
        gs.new(i)
    fleet.send_held(notice=False)
    assert [m.get_type() for m in gs.new(0)] == [m.get_type() for m in gs.new(1)] == ["HEARTBEAT"]
    fleet.send_held(notice=True)
    msgs = gs.new(1)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "STATUSTEXT"]
    assert msgs[1].text.startswith(HELD_TEXT) and msgs[1].severity == mavlink.MAV_SEVERITY_NOTICE
    assert "t=0.0 s" in msgs[1].text


def test_speedup_zero_needs_lockstep_and_reads_one_in_sim_speedup() -> None:
    sc = load_scenario("urban1")
    with pytest.raises(ValueError, match="needs --lockstep"):
        SimConfig(scenario=sc, count=1, speedup=0.0)
    fleet, _ = make(count=1, speedup=0.0)
    assert fleet.vehicles[0].params["SIM_SPEEDUP"] == 1.0
