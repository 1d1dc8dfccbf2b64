"""ArduPlane SITL as cotrack's launcher owns it (tools.ardupilot), with the real binary.

Skipped in one line without a binary, failed under ``CI=true`` (tests.helpers.arduplane). One
vehicle of the windy scenario is taken off and handed over in GUIDED once, and read over SERIAL1
as a ground station would by the tests that share it; a stopped instance leaves nothing; two
launchers started together get different instance numbers, both boot, and stop on SIGTERM and on
a SIGINT they were started ignoring. Speed-up 8; every wait is on the autopilot's clock or on an
event, never a wall-clock guess. The launcher's process handling without a binary:
tests/unit/tools/test_ardupilot_launcher.py.
"""

from __future__ import annotations

import math
import signal
import time

import pytest

from protocol.arduplane import MODE_GUIDED
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink
from tests.helpers.arduplane import (
    arduplane_binary,  # noqa: F401 (the fixture)
    gone,
    launch,
    refused,
    skip_module_without_arduplane,
    until_ready,
    vehicle_lines,
)
from tools.ardupilot.allocation import lease_instance
from tools.ardupilot.instances import SitlInstance
from tools.ardupilot.launch import plan_launch
from tools.ardupilot.link import SitlLink

skip_module_without_arduplane()

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

SPEEDUP = 8.0


@pytest.fixture(scope="module")
def flown(arduplane_binary, tmp_path_factory):  # noqa: F811 (the fixture imported above)
    """One ArduPlane of the windy scenario, handed over in GUIDED: (plan, fleet, results)."""
    plan = plan_launch("windy", 1, arduplane=arduplane_binary)
    t0 = time.monotonic()
    with plan.fleet(tmp_path_factory.mktemp("flown"), SPEEDUP) as fleet:
        results = plan.take_off(fleet)
        print(f"\ntake-off: {time.monotonic() - t0:.1f} s wall from start to GUIDED; {results[0]}")
        yield plan, fleet, results


class _Serial1:
    """SERIAL1 of the flown vehicle, as the ground station would hold it."""

    def __init__(self, fleet, **rates_hz):
        inst = fleet.instances[0]
        self.link = SitlLink(inst.ports.serial1, inst.sysid, speedup=SPEEDUP)
        for name, hz in rates_hz.items():
            self.link.set_message_interval(getattr(mavlink, f"MAVLINK_MSG_ID_{name}"), hz)

    def collect(self, sim_s, until=None):
        """Messages from the autopilot over ``sim_s`` of its clock, or until ``until(messages)``."""
        got, start = [], None
        while True:
            got += self.link.pump(0.05)
            self.link.heartbeat_if_due()
            now = self.link.sim_time_s()
            if now is None:
                continue
            start = now if start is None else start
            if now - start >= sim_s or (until is not None and until(got)):
                return got

    def param(self, name):
        self.link.send(mavlink.MAVLink_param_request_read_message(self.link.sysid, 1, name.encode(), -1))
        got = self.collect(20.0, until=lambda ms: any(m.get_type() == "PARAM_VALUE" and m.param_id == name
                                                        for m in ms))
        values = [m.param_value for m in got if m.get_type() == "PARAM_VALUE" and m.param_id == name]
        assert values, f"no PARAM_VALUE {name} in 20 s of sim time"
        return values[0]

    def close(self):
        self.link.close()


@pytest.fixture
def serial1(flown):
    _, fleet, _ = flown
    s = _Serial1(fleet, GLOBAL_POSITION_INT=10.0, HEARTBEAT=2.0, WIND=2.0)
    yield s
    s.close()


def test_one_vehicle_loiters_in_guided_at_its_start_point(flown, serial1):
    plan, _, results = flown
    target = plan.targets()[0]
    r = results[0]
    assert r.sysid == 1 and abs(r.alt_m - target.alt_m) <= target.alt_tolerance_m
    assert r.distance_m <= target.radius_m + target.radius_margin_m
    assert r.times_s["wait_gps"] < r.times_s["arm"] < r.times_s["reposition"] < r.times_s["done"]
    msgs = serial1.collect(30.0)  # most of a turn at 30 m/s on the 150 m circle
    modes = [m.custom_mode for m in msgs if m.get_type() == "HEARTBEAT"]
    pos = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert modes and set(modes) == {MODE_GUIDED}
    assert len(pos) >= 100
    origin = GeoOrigin(target.lat_deg, target.lon_deg, 0.0)
    quadrants = set()
    for m in pos:
        assert abs(m.relative_alt / 1000.0 - target.alt_m) <= target.alt_tolerance_m
        e, n, _ = origin.geodetic_to_enu(m.lat * 1e-7, m.lon * 1e-7, 0.0)
        assert math.hypot(float(e), float(n)) <= target.radius_m + target.radius_margin_m
        quadrants.add((float(e) > 0, float(n) > 0))
    assert len(quadrants) >= 3  # it circles the point rather than standing off it


def test_serial2_is_free_for_mavproxy_after_the_take_off(flown):
    _, fleet, _ = flown
    assert _heartbeat(fleet.instances[0].url(2), 1) == MODE_GUIDED


def test_the_scenario_is_the_autopilots_parameters(flown, serial1):
    plan, _, _ = flown
    for name, value in plan.setup.parameters().items():
        assert serial1.param(name) == pytest.approx(value, abs=1e-3), name


def test_the_autopilot_estimates_the_scenarios_wind(flown, serial1):
    plan, _, _ = flown
    want_speed, want_from = plan.setup.wind_speed_mps, plan.setup.wind_from_deg
    assert want_speed > 5  # windy: the test means something
    winds = [m for m in serial1.collect(10.0) if m.get_type() == "WIND"]
    assert winds
    w = winds[-1]  # ArduPilot's WIND: direction the wind comes from, degrees
    assert abs((w.direction - want_from + 180.0) % 360.0 - 180.0) < 15.0
    assert w.speed == pytest.approx(want_speed, abs=2.0)


def test_a_stopped_instance_leaves_no_process_and_frees_its_ports(arduplane_binary, tmp_path):  # noqa: F811
    plan = plan_launch("urban1", 1, arduplane=arduplane_binary)
    fleet = plan.fleet(tmp_path, SPEEDUP)  # writes the overlay
    inst = SitlInstance(binary=arduplane_binary, lease=lease_instance(), sysid=1, home=plan.vehicles[0].home,
                        speedup=SPEEDUP, defaults=fleet.defaults, log_path=tmp_path / "sitl.log").start()
    pid, ports, workdir = inst.pid, inst.ports, inst.workdir
    link = SitlLink(ports.serial2, 1, speedup=SPEEDUP)
    deadline = time.monotonic() + 30
    while link.state.mode is None and time.monotonic() < deadline:
        link.pump(0.1)
    link.close()
    assert link.state.mode is not None  # it booted and speaks MAVLink on SERIAL2
    assert inst.stop() in (0, -signal.SIGTERM)  # ended by the SIGTERM, no SIGKILL needed
    assert gone(pid) and workdir is not None and not workdir.exists()
    for port in ports.tcp:
        assert refused(port)
    with lease_instance(ports.instance, ports.instance) as again:  # the number is free again
        assert again.instance == ports.instance


def _heartbeat(url: str, sysid: int) -> int:
    """The custom mode of the first heartbeat of ``sysid`` on ``tcp:HOST:PORT``."""
    link = SitlLink(int(url.rsplit(":", 1)[1]), sysid, speedup=SPEEDUP)
    try:
        deadline = time.monotonic() + 30
        while link.state.mode is None and time.monotonic() < deadline:
            link.pump(0.1)
        assert link.state.mode is not None, f"no heartbeat on {url}"
        return link.state.mode
    finally:
        link.close()


def test_two_launchers_get_different_instances_and_stop_on_sigterm_and_an_ignored_sigint(
        arduplane_binary, tmp_path):  # noqa: F811
    a = launch(arduplane_binary, tmp_path / "a", "--count", "1", "--no-takeoff", speedup=SPEEDUP)
    b = launch(arduplane_binary, tmp_path / "b", "--count", "1", "--no-takeoff", speedup=SPEEDUP,
               ignore_sigint=True)
    va, vb = vehicle_lines(until_ready(a))[0], vehicle_lines(until_ready(b))[0]
    assert va["instance"] != vb["instance"]
    assert va["gcs"] != vb["gcs"] and va["mavproxy"] != vb["mavproxy"]
    for v in (va, vb):
        _heartbeat(v["mavproxy"], 1)  # both boot
    a.send_signal(signal.SIGTERM)
    b.send_signal(signal.SIGINT)
    for proc, v, sig in ((a, va, signal.SIGTERM), (b, vb, signal.SIGINT)):
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        assert out.strip().splitlines()[-1] == f"stopped signal={sig.name}"
        assert gone(int(v["pid"]))
        assert refused(int(v["gcs"].rsplit(":", 1)[1])) and refused(int(v["mavproxy"].rsplit(":", 1)[1]))
