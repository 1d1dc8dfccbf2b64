"""WIND (ardupilotmega 168): every vehicle streams its onboard wind estimate, in sim time.

The estimate (``sim_vehicle.wind_estimate``) converges on the scenario's true wind with seeded
noise; WIND reports it as ArduPilot does: ``direction`` = where the wind comes FROM.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import pytest

from protocol.mavlink_codec import MavlinkCodec, mavlink
from sim_vehicle.config import SimConfig
from sim_vehicle.fleet import SimFleet
from sim_vehicle.scenario import Scenario, WindConfig, load_scenario
from sim_vehicle.wind_estimate import WIND_RATE_HZ
from tests.helpers.determinism import check_seed_determinism

PEER = ("127.0.0.1", 9)
TRUTH_EN = (6.0, -5.0)  # blowing towards east-south-east: it comes from the north-west


class _Transport:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sent.append(data)


def windy(east: float = TRUTH_EN[0], north: float = TRUTH_EN[1], **kw: float) -> Scenario:
    sc = load_scenario("urban1")
    return replace(sc, wind=WindConfig(east, north, **kw))


def make_fleet(scenario: Scenario, count: int = 3, seed: int = 0) -> tuple[SimFleet, list[_Transport]]:
    fleet = SimFleet(SimConfig(scenario=scenario, count=count, seed=seed), boot_unix_s=0.0)
    trs = []
    for i in range(count):
        tr = _Transport()
        fleet.transports[i] = tr
        fleet.peers[i][PEER] = time.monotonic()
        trs.append(tr)
    return fleet, trs


def received(tr: _Transport) -> list:
    rx = MavlinkCodec(255, 190)
    return [m for d in tr.sent for m in rx.parse(d)]


def wind_en(msg) -> tuple[float, float]:
    """(east, north) the wind blows towards, from WIND's 'comes from' direction and speed."""
    d = math.radians(msg.direction)
    return -msg.speed * math.sin(d), -msg.speed * math.cos(d)


def run_with_times(fleet: SimFleet, trs: list[_Transport], seconds: float) -> list[list[tuple[float, object]]]:
    """Run; return per vehicle the (sim time sent, WIND) pairs."""
    out: list[list[tuple[float, object]]] = [[] for _ in trs]
    seen = [0] * len(trs)
    fleet.start()
    for _ in range(int(round(seconds / fleet.world.dt_phys))):
        fleet.tick()
        for i, tr in enumerate(trs):
            if len(tr.sent) > seen[i]:
                rx = MavlinkCodec(255, 190)
                for d in tr.sent[seen[i]:]:
                    for m in rx.parse(d):
                        if m.get_type() == "WIND":
                            out[i].append((fleet.world.t_s, m))
                seen[i] = len(tr.sent)
    return out


def test_wind_streams_every_vehicles_estimate_at_2_hz_of_sim_time() -> None:
    fleet, trs = make_fleet(windy())
    winds = run_with_times(fleet, trs, 30.0)
    noise = fleet.world.wind_estimate.noise_std
    for i, w in enumerate(winds):
        assert len(w) == pytest.approx(30.0 * WIND_RATE_HZ, abs=1)
        assert all(m.get_srcSystem() == i + 1 for _, m in w)
        late = [m for t, m in w if t >= 25.0]  # five settling time constants
        assert late
        for m in late:
            e, n = wind_en(m)
            assert math.hypot(e - TRUTH_EN[0], n - TRUTH_EN[1]) < 4.0 * noise
            assert m.speed_z == 0.0
        # the estimate, not the truth: the seeded error is there
        assert any(abs(m.speed - math.hypot(*TRUTH_EN)) > 1e-3 for m in late)
    early = [m for t, m in winds[0] if t <= 1.0]
    assert early and all(m.speed < 0.5 * math.hypot(*TRUTH_EN) for m in early)  # still converging
    truth_from = (math.degrees(math.atan2(-TRUTH_EN[0], -TRUTH_EN[1])) + 360.0) % 360.0
    assert truth_from == pytest.approx(309.8, abs=0.1)  # north-west
    last = winds[0][-1][1]
    assert abs((last.direction - truth_from + 180.0) % 360.0 - 180.0) < 20.0


def test_wind_values_are_the_worlds_estimate_and_seeded() -> None:
    def after_12_s(seed: int) -> SimFleet:
        fleet, _ = make_fleet(windy(), count=2, seed=seed)
        fleet.world.step(12.0)
        return fleet

    wind = lambda f, i: f.vehicles[i].build_message(168, f.world.t_s)  # noqa: E731
    runs = check_seed_determinism(after_12_s, 4, other_seed=5, key=lambda f: (wind(f, 0).speed, wind(f, 0).direction),
                                  differ_key=lambda f: wind(f, 0).speed)
    a = runs.same[0]
    for i in range(2):
        m = a.vehicles[i].build_message(mavlink.MAVLINK_MSG_ID_WIND, a.world.t_s)
        speed, direction = a.world.wind_estimate.speed_direction(i)
        assert (m.speed, m.direction) == pytest.approx((speed, direction), rel=1e-6)
    assert wind(a, 0).speed != wind(a, 1).speed  # each vehicle has its own estimate error


def test_zero_wind_reports_about_zero() -> None:
    fleet, trs = make_fleet(load_scenario("urban1"))
    assert fleet.world.wind == (0.0, 0.0)
    winds = run_with_times(fleet, trs, 20.0)
    noise = fleet.world.wind_estimate.noise_std
    for w in winds:
        assert w and all(m.speed < 4.0 * noise for _, m in w)
    quiet, qtrs = make_fleet(windy(0.0, 0.0, estimate_noise_mps=0.0), count=1)
    w = run_with_times(quiet, qtrs, 3.0)[0]
    assert w and all(m.speed == 0.0 and m.direction == 0.0 for _, m in w)


def test_wind_rate_follows_set_message_interval_and_request_data_stream() -> None:
    fleet, trs = make_fleet(windy(), count=1)
    v = fleet.vehicles[0]
    gcs = MavlinkCodec(255, 190)

    def deliver(msg) -> list:
        out = []
        for m in MavlinkCodec(1, 1, own_system_id=1).parse(gcs.encode(msg)):
            out += v.handle(m, fleet.world.t_s)
        return out

    out = deliver(mavlink.MAVLink_command_long_message(1, 1, 510, 0, 168, 0, 0, 0, 0, 0, 0))
    assert out[1].get_type() == "MESSAGE_INTERVAL" and out[1].interval_us == 500_000
    deliver(mavlink.MAVLink_command_long_message(1, 1, 511, 0, 168, 100_000, 0, 0, 0, 0, 0))  # 10 Hz
    assert len(run_with_times(fleet, trs, 4.0)[0]) == pytest.approx(40, abs=1)
    deliver(mavlink.MAVLink_request_data_stream_message(1, 1, 12, 1, 0))  # stop EXTRA3
    trs[0].sent.clear()
    assert run_with_times(fleet, trs, 3.0)[0] == []
