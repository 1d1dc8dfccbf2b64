"""A pointable scenario behind ``sim-vehicle --autopilot``: ArduPlane SITL's own mount is the camera's gimbal.

Skipped in one line without a binary, failed under ``CI=true`` (tests.helpers.arduplane). One
ArduPlane of downtown-pointable (tools.ardupilot's overlay configures its mount: ``MNT1_*``)
stands on the ground, bridged; a ground station on the bridge's endpoint points the gimbal with
the protocol v2 commands to the autopilot (component 1), gets ArduPilot's ACKs and its
``GIMBAL_DEVICE_ATTITUDE_STATUS`` routed through, and the truth log shows the world's camera
turned where ArduPilot's mount looks (the true heading + its vehicle-frame yaw; its pitch). Every wait is
for a message or a truth-log row, with generous wall-clock bounds.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import pytest

from protocol.gimbal import quaternion_pointing
from protocol.mavlink_codec import mavlink
from tests.helpers.arduplane import arduplane_binary, skip_module_without_arduplane  # noqa: F401
from tests.helpers.sim import MavClient, SimProcess
from tools.ardupilot.launch import plan_launch

skip_module_without_arduplane()

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

SPEEDUP = 4.0
ml = mavlink


def last_row(path: Path) -> dict[str, str] | None:
    if not path.exists():
        return None
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return rows[-1] if rows else None


def wait_row(path: Path, cond: object, timeout_s: float = 90.0) -> dict[str, str]:
    deadline = time.monotonic() + timeout_s
    row = None
    while time.monotonic() < deadline:
        row = last_row(path)
        if row is not None and cond(row):  # type: ignore[operator]
            return row
        time.sleep(0.2)
    raise AssertionError(f"no truth row as wanted within {timeout_s} s; last {row}")


def test_the_ground_station_points_ardupilots_mount_and_the_world_camera_follows(arduplane_binary,  # noqa: F811
                                                                                   tmp_path: Path) -> None:
    plan = plan_launch("downtown-pointable", 1, arduplane=arduplane_binary)
    truth = tmp_path / "truth.csv"
    with plan.fleet(tmp_path, SPEEDUP) as fleet:
        args = ["--autopilot", fleet.instances[0].url(1), "--truth-log", str(truth)]
        with SimProcess(count=1, speedup=SPEEDUP, scenario="downtown-pointable", args=args,
                        ready_timeout_s=120) as sim:
            (v,) = sim.vehicles
            with MavClient(v, components=None) as c:
                c.recv("HEARTBEAT", 30, cond=lambda m: m.get_srcComponent() == 1)
                att = c.recv("GIMBAL_DEVICE_ATTITUDE_STATUS", 60, cond=lambda m: m.get_srcComponent() == 1)
                assert math.degrees(quaternion_pointing(att.q)[1]) == pytest.approx(-90.0, abs=0.5)  # starts down
                c.mav.command_long_send(v.sysid, 1, ml.MAV_CMD_REQUEST_MESSAGE, 0,
                                        ml.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION, 0, 0, 0, 0, 0, 0)
                info = c.recv("GIMBAL_MANAGER_INFORMATION", 30)
                assert (math.degrees(info.pitch_min), math.degrees(info.pitch_max)) == pytest.approx((-90.0, -30.0),
                                                                                                     abs=1e-3)
                ack = c.command(ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -40.0, 120.0, math.nan, math.nan,
                                ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK, 0, 0, timeout_s=30)
                assert ack.result == ml.MAV_RESULT_ACCEPTED
                att = c.recv("GIMBAL_DEVICE_ATTITUDE_STATUS", 60, cond=lambda m: m.get_srcComponent() == 1
                             and abs(math.degrees(quaternion_pointing(m.q)[1]) + 40.0) < 0.5)
                assert att.flags & ml.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
                # ArduPilot holds 120 deg from north by its own heading estimate, which settles on the
                # truth with the EKF; the world's camera looks its vehicle-frame yaw from the true heading
                row = wait_row(truth, lambda r: abs(float(r["uav1_cam_pitch_deg"]) + 40.0) < 0.5
                               and abs(math.remainder(float(r["uav1_cam_yaw_deg"]) - 120.0, 360.0)) < 3.0)
                c.drain()  # a fresh one, of about the newest truth row's time
                att = c.recv("GIMBAL_DEVICE_ATTITUDE_STATUS", 30, cond=lambda m: m.get_srcComponent() == 1)
                rel = math.degrees(quaternion_pointing(att.q)[0])
                with open(truth, newline="", encoding="utf-8") as fh:
                    prev, row = list(csv.DictReader(fh))[-2:]
        # The attitude report and the newest 1 s truth row are up to one row apart, and the relative
        # yaw moves meanwhile (the earth-locked gimbal follows ArduPilot's heading estimate as its
        # EKF settles, and the plane's turns): they agree to 2 deg plus its change over one row.
        def seen_of(r: dict[str, str]) -> float:
            return math.remainder(float(r["uav1_cam_yaw_deg"]) - float(r["uav1_yaw_deg"]), 360.0)

        drift = abs(math.remainder(seen_of(row) - seen_of(prev), 360.0))
        assert abs(math.remainder(seen_of(row) - rel, 360.0)) <= 2.0 + drift, (row, rel, drift)
