"""--link impairments wired into the fleet, without sockets: seq gaps, counters, seeds, uplink
delay in sim time, and the lockstep control channel that bypasses them."""

from __future__ import annotations

import pytest

from protocol.lockstep import LOCKSTEP_COMMAND, release_message
from protocol.mavlink_codec import MavlinkCodec, mavlink
from sim_vehicle.__main__ import parse_args
from sim_vehicle.config import SimConfig
from sim_vehicle.fleet import SimFleet
from sim_vehicle.impairments import LinkSpecError, impairment_for, parse_link_spec
from sim_vehicle.scenario import load_scenario
from tests.helpers.determinism import assert_same_outcome, check_seed_determinism
from tests.helpers.fleet import PEER, FakeTransport, wired_fleet


def make(links: tuple[str, ...], seed: int = 0, count: int = 2, **kw) -> tuple[SimFleet, list[FakeTransport]]:
    return wired_fleet(SimConfig(scenario=load_scenario("urban1"), count=count, seed=seed,
                                 links=tuple(parse_link_spec(t) for t in links), **kw))


def run(fleet: SimFleet, seconds: float) -> None:
    for _ in range(int(round(seconds / fleet.world.dt_phys))):
        fleet.tick()


def decode(tr: FakeTransport) -> list:
    rx = MavlinkCodec(255, 190)
    return [m for data in tr.sent for m in rx.parse(data)]


def seq_gaps(msgs: list) -> int:
    seqs = [m.get_seq() for m in msgs]
    return sum((b - a - 1) % 256 for a, b in zip(seqs, seqs[1:]))


def test_loss_drops_frames_the_receiver_sees_as_seq_gaps_and_the_counters_count_them() -> None:
    fleet, trs = make(("1:loss=0.3",))
    run(fleet, 20.0)
    lossy, clean = decode(trs[0]), decode(trs[1])
    c = fleet.counters(0)
    assert c["link_dropped"] == fleet.tx_frames[0] - len(lossy) > 0
    assert c["link_dropped"] / fleet.tx_frames[0] == pytest.approx(0.3, abs=0.05)
    assert seq_gaps(lossy) == c["link_dropped"] - (fleet.tx_frames[0] - 1 - lossy[-1].get_seq()) % 256
    assert seq_gaps(clean) == 0 and len(clean) == fleet.tx_frames[1]
    assert fleet.counters(1) == {"tx_frames": fleet.tx_frames[1], "link_dropped": 0,
                                 "link_duplicated": 0, "link_delayed": 0, "releases_denied": 0}


def test_same_seed_same_fates_other_seed_other_fates() -> None:
    spec = ("all:loss=0.2,dup=0.1,delay=0.05,jitter=0.1",)

    def fates(seed: int) -> tuple[list[bytes], dict[str, int]]:
        fleet, trs = make(spec, seed=seed)
        run(fleet, 10.0)
        return [bytes(b) for b in trs[0].sent], fleet.counters(0)

    # other seed: other fates (the world differs too, so compare what happened to frames)
    runs = check_seed_determinism(fates, 3, other_seed=4, differ_key=lambda r: r[1])
    counters = runs.same[0][1]
    assert counters["link_duplicated"] > 0 and counters["link_delayed"] > 0


def test_one_vehicles_fates_do_not_depend_on_the_others_settings() -> None:
    def first_vehicle_sent(links: tuple[str, ...]) -> list[bytes]:
        fleet, trs = make(links)
        run(fleet, 5.0)
        return trs[0].sent

    assert_same_outcome(lambda: first_vehicle_sent(("1:loss=0.3",)),
                        lambda: first_vehicle_sent(("1:loss=0.3", "2:loss=0.5,delay=0.2")),
                        names=("vehicle 1 alone impaired", "vehicle 2 impaired too"))


def test_uplink_delay_is_sim_time_and_the_reply_takes_the_downlink_delay_too() -> None:
    fleet, trs = make(("1:delay=0.5",), count=1)
    run(fleet, 1.0)
    gs = MavlinkCodec(255, 190)
    before = len(decode(trs[0]))
    fleet.on_datagram(0, gs.encode(mavlink.MAVLink_param_request_read_message(1, 1, b"SYSID_THISMAV", -1)), PEER)
    got_at = None
    t0 = fleet.world.t_s
    for _ in range(100):
        fleet.tick()
        if got_at is None and any(m.get_type() == "PARAM_VALUE" for m in decode(trs[0])[before:]):
            got_at = fleet.world.t_s - t0
    assert got_at == pytest.approx(1.0, abs=0.03)  # 0.5 s up + 0.5 s down


def test_lockstep_release_and_ack_bypass_the_impairments() -> None:
    fleet, trs = make(("all:loss=0.9",), count=1, lockstep=True)
    gs = MavlinkCodec(255, 190)
    for k in range(1, 21):
        fleet.on_datagram(0, gs.encode(release_message(1, 5 * k)), PEER)
        while fleet.ticks < fleet.lockstep_target():
            fleet.tick()
    got = [m.result_param2 for m in decode(trs[0])
           if m.get_type() == "COMMAND_ACK" and m.command == LOCKSTEP_COMMAND]
    assert got == [5 * k for k in range(1, 21)]
    assert fleet.counters(0)["link_dropped"] > 0


def test_later_specs_override_earlier_ones_and_bad_specs_are_one_line_errors(capsys) -> None:
    specs = tuple(parse_link_spec(t) for t in ("all:loss=0.2", "2:delay=0.1", "3:loss=0"))
    assert impairment_for(specs, 1).loss == 0.2
    assert impairment_for(specs, 2).loss == 0.0 and impairment_for(specs, 2).delay_s == 0.1
    assert impairment_for(specs, 3) is None  # a clean spec restores a perfect link
    cfg = parse_args(["--link", "all:loss=0.1", "--link", "2:delay=0.2"])
    assert [s.sysids for s in cfg.links] == [None, frozenset({2})]
    with pytest.raises(LinkSpecError, match="no vehicle 5"):
        SimConfig(scenario=load_scenario("urban1"), count=3, links=(parse_link_spec("5:loss=0.1"),))
    for bad in (["--link", "all:lose=0.1"], ["--link", "1:loss=2"], ["--link", "9:loss=0.1"],
                ["--link", "x:loss=0.1"], ["--link", "all"]):
        with pytest.raises(SystemExit) as exc:
            parse_args(bad)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("sim-vehicle: error: --link"), err
