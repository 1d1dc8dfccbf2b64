"""sim_vehicle.fleet / app / __main__ without sockets: CLI parsing, the fleet tick, determinism."""

from __future__ import annotations

import csv
import math
import time

import pytest

from protocol.mavlink_codec import MavlinkCodec, signing_key
from sim_vehicle.__main__ import parse_args
from sim_vehicle.config import SimConfig
from sim_vehicle.fleet import SimFleet
from sim_vehicle.impairments import LinkOutage
from sim_vehicle.scenario import load_scenario
from sim_vehicle.truth_log import TruthLogWriter
from tests.helpers.determinism import check_seed_determinism

PEER = ("127.0.0.1", 9)


class FakeTransport:
    """Records what the fleet sends instead of using a socket."""

    def __init__(self) -> None:
        self.sent: list[tuple[bytes, tuple[str, int]]] = []

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sent.append((data, addr))


def make_fleet(seed: int = 0, count: int = 3, **kw) -> tuple[SimFleet, list[FakeTransport]]:
    cfg = SimConfig(scenario=load_scenario("urban1"), count=count, seed=seed, **kw)
    fleet = SimFleet(cfg, boot_unix_s=1_800_000_000.0)
    trs = []
    for i in range(count):
        tr = FakeTransport()
        fleet.transports[i] = tr
        fleet.peers[i][PEER] = time.monotonic()
        trs.append(tr)
    return fleet, trs


def run(fleet: SimFleet, seconds: float) -> None:
    fleet.start()
    for _ in range(int(round(seconds / fleet.world.dt_phys))):
        fleet.tick()


def decode(tr: FakeTransport, sysid: int, key: bytes | None = None) -> list:
    rx = MavlinkCodec(255, 190, key=key)
    out = []
    for data, _ in tr.sent:
        out += rx.parse(data)
    assert all(m.get_srcSystem() == sysid for m in out)
    return out


def test_cli_builds_config_and_rejects_bad_arguments(tmp_path) -> None:
    cfg = parse_args(["--scenario", "urban2", "--count", "4", "--base-port", "15000", "--speedup", "8",
                      "--seed", "3", "--out", "udp:127.0.0.1:14550", "--out", "127.0.0.1:14551",
                      "--signing-key", "pw", "--truth-log", str(tmp_path / "t.csv"), "--duration", "30",
                      "--param", "fs_gcs_enabl=1", "--link-outage", "2:10:20"])
    assert (cfg.count, cfg.base_port, cfg.speedup, cfg.seed) == (4, 15000, 8.0, 3)
    assert cfg.scenario.name == "urban2"
    assert cfg.outs == (("127.0.0.1", 14550), ("127.0.0.1", 14551))
    assert cfg.signing_key == signing_key("pw")
    assert cfg.params == {"FS_GCS_ENABL": 1.0}
    assert cfg.link_outages == (LinkOutage(2, 10.0, 20.0),)
    assert parse_args([]).count == 3  # the scenario's fleet
    for bad in (["--out", "nowhere"], ["--link-outage", "1:5"], ["--scenario", str(tmp_path / "no.toml")],
                ["--speedup", "0"], ["--count", "0"], ["--base-port", "65530", "--count", "3"]):
        with pytest.raises(SystemExit) as exc:
            parse_args(bad)
        assert exc.value.code == 2


def test_fleet_streams_at_sim_rates_to_every_peer() -> None:
    fleet, trs = make_fleet()
    run(fleet, 10.0)
    for i, tr in enumerate(trs):
        msgs = decode(tr, i + 1)
        kinds = [m.get_type() for m in msgs]
        assert kinds.count("HEARTBEAT") == pytest.approx(10, abs=1)
        assert kinds.count("ATTITUDE") == pytest.approx(100, abs=1)
        assert kinds.count("GLOBAL_POSITION_INT") == pytest.approx(50, abs=1)
        assert all(addr == PEER for _, addr in tr.sent)
    cams = [m for m in decode(trs[2], 3) if m.get_type() == "CAMERA_TRACKING_GEO_STATUS"]
    assert 1 <= len(cams) <= 21  # UAV 3 starts next to the target; at most 2 Hz


def test_same_seed_same_bytes_different_seed_different_detections() -> None:
    def sent(seed: int) -> list[FakeTransport]:
        fleet, trs = make_fleet(seed=seed)
        run(fleet, 8.0)
        return trs

    def fixes(trs: list[FakeTransport]) -> list[tuple[int, int]]:
        return [(m.lat, m.lon) for m in decode(trs[2], 3) if m.get_type() == "CAMERA_TRACKING_GEO_STATUS"]

    runs = check_seed_determinism(sent, 5, other_seed=6, key=lambda trs: [d for d, _ in trs[2].sent],
                                  differ_key=fixes)
    assert fixes(runs.same[0]) and fixes(runs.other)


def test_out_addresses_get_the_stream_once_and_signing_applies() -> None:
    key = signing_key("k")
    fleet, trs = make_fleet(count=1, outs=(("localhost", 14550), PEER), signing_key=key)
    run(fleet, 2.0)
    addrs = {addr for _, addr in trs[0].sent}
    assert addrs == {PEER, ("127.0.0.1", 14550)}  # PEER is both a peer and an --out: sent once
    n_peer = sum(1 for _, a in trs[0].sent if a == PEER)
    n_out = sum(1 for _, a in trs[0].sent if a != PEER)
    assert n_peer == n_out
    assert all(d[2] & 0x01 for d, _ in trs[0].sent)  # every frame signed
    rx = MavlinkCodec(255, 190, key=key)
    assert sum(len(rx.parse(d)) for d, a in trs[0].sent if a == PEER) == n_peer  # all verify
    assert rx.counters.bad_signature == 0


def test_link_outage_silences_a_vehicle_and_truth_log_rows(tmp_path) -> None:
    fleet, trs = make_fleet(count=2, link_outages=(LinkOutage(2, 2.0, 6.0),))
    fleet.truth = TruthLogWriter(tmp_path / "t.csv", 2)
    run(fleet, 8.0)
    fleet.truth.close()
    times = [m.time_boot_ms / 1000.0 for m in decode(trs[1], 2) if m.get_type() == "SYSTEM_TIME"]
    assert times and not any(2.0 <= t < 6.0 for t in times)
    assert any(t >= 6.0 for t in times)
    other = [m.time_boot_ms / 1000.0 for m in decode(trs[0], 1) if m.get_type() == "SYSTEM_TIME"]
    assert any(2.0 <= t < 6.0 for t in other)
    with open(tmp_path / "t.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["t"]) for r in rows] == [float(k) for k in range(1, 9)]  # t = Ts .. duration


def test_peers_are_remembered_lru_and_optionally_expire() -> None:
    from protocol.mavlink_codec import mavlink

    fleet, _ = make_fleet(count=1, peer_timeout_s=5.0)
    hb = MavlinkCodec(255, 190).encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    for port in range(20000, 20020):
        fleet.on_datagram(0, hb, ("127.0.0.1", port))
    fleet.on_datagram(0, b"garbage", ("127.0.0.1", 30000))  # invalid: never a peer
    peers = fleet.peers[0]
    assert len(peers) == 16 and ("127.0.0.1", 20019) in peers and ("127.0.0.1", 30000) not in peers
    assert ("127.0.0.1", 20003) not in peers  # least recently heard dropped first
    fleet.prune_peers(time.monotonic() + 4.0)
    assert len(peers) == 16
    fleet.prune_peers(time.monotonic() + 6.0)
    assert not peers


# ------------------------------------------------------------------ hidden roll lag (--roll-lag)


def _guided_roll_response(roll_lag_s: float, seconds: float, roll_deg: float = 30.0) -> tuple[list[float], dict]:
    """SimFleet of one in GUIDED, a roll setpoint at t = 0; the roll every tick and the parameters."""
    from protocol.frames import euler_to_quaternion
    from protocol.mavlink_codec import mavlink

    fleet, _ = make_fleet(count=1, roll_lag_s=roll_lag_s)
    v = fleet.vehicles[0]
    gcs = MavlinkCodec(255, 190)
    rx = MavlinkCodec(1, 1, own_system_id=1)

    def deliver(msg) -> list:
        return [r for m in rx.parse(gcs.encode(msg)) for r in v.handle(m, fleet.world.t_s)]

    deliver(mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0))
    fleet.world.roll[:] = 0.0
    q = euler_to_quaternion(math.radians(roll_deg), 0.0, 0.0)
    rolls = []
    for _ in range(int(round(seconds / fleet.world.dt_phys))):
        deliver(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 198, q, 0, 0, 0, 0))
        fleet.tick()
        rolls.append(math.degrees(float(fleet.world.roll[0])))
    params = {m.param_id: m.param_value
              for m in deliver(mavlink.MAVLink_param_request_list_message(1, 1))}
    return rolls, params


def test_roll_lag_slows_the_roll_response_but_the_parameters_stay_advertised() -> None:
    dt = 1.0 / load_scenario("urban1").timing.physics_rate_hz
    plain, p_plain = _guided_roll_response(0.0, 4.0)
    lagged, p_lagged = _guided_roll_response(0.5, 4.0)
    tau = p_plain["RLL2SRV_TCONST"]
    assert tau == pytest.approx(load_scenario("urban1").vehicle.roll_time_constant_s)
    assert p_lagged == p_plain  # nothing reports the hidden stage
    k = int(round(3 * tau / dt))  # three advertised time constants after the step
    assert plain[k] == pytest.approx(30.0, abs=2.0)  # the advertised loop is about there
    assert lagged[k] < 0.7 * plain[k]  # the lagged plane is far behind
    assert all(b <= a + 1e-9 for a, b in zip(plain, lagged))  # never ahead
    assert lagged[-1] == pytest.approx(30.0, abs=0.5)  # same steady state


def test_roll_lag_is_validated() -> None:
    assert parse_args(["--roll-lag", "0.4"]).roll_lag_s == 0.4
    assert parse_args([]).roll_lag_s == 0.0
    for bad in ("-0.1", "nan", "inf"):
        with pytest.raises(SystemExit) as exc:
            parse_args(["--roll-lag", bad])
        assert exc.value.code == 2
        with pytest.raises(ValueError, match="--roll-lag"):
            SimConfig(scenario=load_scenario("urban1"), count=1, roll_lag_s=float(bad))


def test_bind_error_goes_to_stderr_naming_the_port_and_the_vehicle(capsys) -> None:
    import socket

    from sim_vehicle.__main__ import main
    from tests.helpers.net import free_udp_block

    base = free_udp_block(2)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", base + 10))  # vehicle 2's port
        rc = main(["--count", "2", "--base-port", str(base), "--duration", "1"])
    out, err = capsys.readouterr()
    assert rc == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert f"127.0.0.1:{base + 10}" in lines[0] and "sysid 2" in lines[0]
    assert "in use" in lines[0].lower()
    assert out == ""  # nothing on the protocol stream: no "vehicle"/"ready" line, no error
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as again:  # vehicle 1's port was released
        again.bind(("127.0.0.1", base))


def test_truth_duration_cuts_the_truth_log_at_the_run_length(tmp_path) -> None:
    """A 100 s demo stops the simulator a few seconds after t = 100: still exactly 100 rows."""
    fleet, _ = make_fleet(count=2, truth_duration_s=5.0)
    fleet.truth = TruthLogWriter(tmp_path / "t.csv", 2)
    run(fleet, 8.0)  # the process runs on past the truth duration
    fleet.truth.close()
    with open(tmp_path / "t.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["t"]) for r in rows] == [1.0, 2.0, 3.0, 4.0, 5.0]  # t = Ts .. truth duration
    assert parse_args(["--truth-duration", "100"]).truth_duration_s == 100.0
    assert parse_args([]).truth_duration_s is None
    for bad in ("0", "-1", "nan"):
        with pytest.raises(SystemExit):
            parse_args(["--truth-duration", bad])


def test_help_is_plain_text() -> None:
    from sim_vehicle.__main__ import build_parser

    text = build_parser().format_help()
    for markup in ("``", ":mod:", ":class:", ":func:", "\n.. "):
        assert markup not in text, markup
    assert "system id i+1" in text and "--roll-lag" in text and "--truth-duration" in text
