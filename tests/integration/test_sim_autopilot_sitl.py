"""``sim-vehicle --autopilot tcp:...`` around a real ArduPlane SITL (tools.ardupilot launches it).

Skipped in one line without a binary, failed under ``CI=true`` (tests.helpers.arduplane). One
instance of urban1 at speed-up 4 is bridged on its SERIAL1; a ground station on the bridge's UDP
endpoint (pymavlink, as MAVProxy's ``--master=udpout:`` would) gets the autopilot's HEARTBEAT and
PARAM answers routed through, and the camera component's HEARTBEAT, CAMERA_INFORMATION and
COMMAND_ACKs; a listener on ``--out`` (MAVProxy's ``--master=udpin:``) gets both components. Then
the plane takes off over SERIAL2 while bridged, and the truth log follows its flight. Every wait
is for a message or a line, with generous wall-clock bounds.
"""

from __future__ import annotations

import csv
import json
import math
import time

import numpy as np
import pytest

from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink
from sim_vehicle.scenario import load_scenario
from tests.helpers.arduplane import arduplane_binary, skip_module_without_arduplane  # noqa: F401
from tests.helpers.net import free_udp_block
from tests.helpers.sim import MavClient, SimProcess
from tools.ardupilot.launch import plan_launch

skip_module_without_arduplane()

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

SPEEDUP = 4.0
SC = load_scenario("urban1")


@pytest.fixture(scope="module")
def bridged(arduplane_binary, tmp_path_factory):  # noqa: F811 (the fixture imported above)
    """(plan, fleet, sim, run_dir, out_port): one ArduPlane on the ground, bridged."""
    run = tmp_path_factory.mktemp("bridged")
    plan = plan_launch("urban1", 1, arduplane=arduplane_binary)
    out = free_udp_block(1, 1)
    with plan.fleet(run, SPEEDUP) as fleet:
        args = ["--autopilot", fleet.instances[0].url(1), "--truth-log", str(run / "truth.csv"),
                "--out", f"udp:127.0.0.1:{out}"]
        with SimProcess(count=1, speedup=SPEEDUP, args=args, ready_timeout_s=120) as sim:
            yield plan, fleet, sim, run, out


def test_a_ground_station_gets_the_autopilot_routed_through_and_the_camera_component(bridged) -> None:
    _plan, fleet, sim, _run, _out = bridged
    (v,) = sim.vehicles
    assert v.sysid == fleet.instances[0].sysid
    with MavClient(v, components=None) as c:
        hb = c.recv("HEARTBEAT", 20, cond=lambda m: m.get_srcComponent() == 1)
        assert (hb.autopilot, hb.type) == (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_TYPE_FIXED_WING)
        cam = c.recv("HEARTBEAT", 20, cond=lambda m: m.get_srcComponent() == 100)
        assert (cam.type, cam.autopilot) == (mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID)
        assert c.param_get("AIRSPEED_CRUISE", timeout_s=20) == pytest.approx(SC.vehicle.airspeed_mps)
        c.mav.command_long_send(v.sysid, 100, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION, 0, 0, 0, 0, 0, 0)
        ack = c.recv("COMMAND_ACK", 20, cond=lambda m: m.get_srcComponent() == 100)
        assert (ack.command, ack.result) == (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_RESULT_ACCEPTED)
        info = c.recv("CAMERA_INFORMATION", 20)
        half = math.degrees(math.atan(info.sensor_size_h / (2 * info.focal_length)))
        assert info.get_srcComponent() == 100 and half == pytest.approx(SC.sensor.fov_half_angle_deg, abs=1e-4)
        c.mav.command_long_send(v.sysid, 100, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS, 200000, 0, 0, 0, 0, 0)
        ack = c.recv("COMMAND_ACK", 20, cond=lambda m: m.get_srcComponent() == 100
                     and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == (255, 190)


def test_a_listener_on_out_sees_both_components_as_mavproxy_would(bridged) -> None:
    from pymavlink import mavutil

    _plan, fleet, _sim, _run, out = bridged
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{out}", dialect="ardupilotmega")
    try:
        seen: set[int] = set()
        deadline = time.monotonic() + 30
        while seen != {1, 100} and time.monotonic() < deadline:
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if m is not None and m.get_srcSystem() == fleet.instances[0].sysid:
                seen.add(m.get_srcComponent())
        assert seen == {1, 100}
    finally:
        conn.close()


def test_the_truth_log_follows_the_autopilot_through_its_take_off(bridged) -> None:
    plan, fleet, sim, run, _out = bridged
    results = plan.take_off(fleet)  # over SERIAL2, while the bridge holds SERIAL1
    origin = GeoOrigin(SC.origin.lat_deg, SC.origin.lon_deg, SC.origin.alt_m)
    track = []
    with MavClient(sim.vehicles[0]) as c:  # the autopilot's own estimate, routed through the bridge
        for m in c.collect(4.0, "GLOBAL_POSITION_INT"):
            e, n, _u = origin.geodetic_to_enu(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
            track.append((float(e), float(n)))
    res = sim.stop()
    assert res.returncode == 0, res.stderr
    stats = res.stats[fleet.instances[0].sysid]
    print("\n" + " ".join(f"{k}={v}" for k, v in stats.items() if k.startswith("truth_")), res.done)
    assert stats["truth_interpolated_ticks"] > 0.9 * sum(v for k, v in stats.items() if k.endswith("_ticks"))
    assert stats["route_loops_dropped"] == 0 and stats["ap_bad_crc"] == 0 and stats["truth_samples"] > 100
    assert any(line.endswith("truth_source=SIM_STATE") for line in res.stdout if line.startswith("autopilot "))
    with open(run / "truth.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    last = rows[-1]
    assert float(last["uav1_z"]) == pytest.approx(results[0].alt_m, abs=15.0)  # in the air at the GUIDED height
    # the last truth rows lie on the path the autopilot reported (EKF vs SITL truth: a few metres)
    pts = np.array(track)
    tail = [(float(r["uav1_x"]), float(r["uav1_y"])) for r in rows[-3:]]
    gaps = [float(np.min(np.hypot(pts[:, 0] - x, pts[:, 1] - y))) for x, y in tail]
    print(f"\ntruth rows to the reported path: {', '.join(f'{g:.1f}' for g in gaps)} m; take-off {results[0]}")
    assert max(gaps) < 15.0
    summary = json.loads((run / "truth.csv.summary.json").read_text())
    assert summary["source"] == "autopilots" and summary["autopilots"][0]["truth_source"] == "SIM_STATE"
