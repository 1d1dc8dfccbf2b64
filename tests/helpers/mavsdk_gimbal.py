"""MAVSDK's Gimbal plugin against a simulated vehicle, in a child process (``python -m tests.helpers.mavsdk_gimbal URL``).

Keeps MAVSDK (the native 4.x binding, libcmavsdk) out of the pytest process, as
:class:`tests.helpers.interop.MavsdkProbe` does. It prints one JSON object per line:

- ``{"event": "gimbals", "list": [...]}``: the plugin's gimbal list once it has one (MAVSDK
  finds a gimbal manager by asking every component that sends a heartbeat for
  ``GIMBAL_MANAGER_INFORMATION``, then the device named there for ``GIMBAL_DEVICE_INFORMATION``);
- ``{"event": "result", "call": ..., "result": ...}`` for each call it makes (take control,
  angles once and streamed, an angle outside the limits, a region of interest, release);
- ``{"event": "attitude", ...}``: the attitude MAVSDK reports (from
  ``GIMBAL_DEVICE_ATTITUDE_STATUS``), north-referenced Euler angles in degrees, after each call;
- ``{"event": "control", ...}``: the control status (from ``GIMBAL_MANAGER_STATUS``).

Each step waits until the attitude is within 0.5 deg of where it should look (for the region
of interest: from the aircraft's position now, MAVSDK's telemetry), with a generous timeout,
and reports how far off it is then. ``LAT LON`` give the region of interest (on the ground).
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Any


def emit(**kw: Any) -> None:
    print(json.dumps(kw, default=str, allow_nan=True), flush=True)


def main(url: str, roi_lat: float, roi_lon: float) -> int:
    import pymap3d
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.gimbal import ControlMode, Gimbal, GimbalError, GimbalMode, SendMode
    from mavsdk.plugins.telemetry import Telemetry

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    emit(event="connection", result=str(sdk.add_any_connection(url)), version=sdk.version())
    system = sdk.first_autopilot(timeout_s=30.0)
    if system is None:
        emit(event="error", what="no autopilot found")
        return 2
    gimbal = Gimbal(system)
    tel = Telemetry(system)
    deadline = time.monotonic() + 60.0
    items: list[Any] = []
    while not items and time.monotonic() < deadline:
        items = list(gimbal.gimbal_list().gimbals)
        time.sleep(0.2)
    emit(event="gimbals", list=[{"gimbal_id": g.gimbal_id, "manager_compid": g.gimbal_manager_component_id,
                                 "device_id": g.gimbal_device_id, "vendor": g.vendor_name, "model": g.model_name}
                                for g in items])
    if not items:
        return 3
    gid = items[0].gimbal_id

    def call(name: str, fn: Any, *args: Any) -> None:
        try:
            result = fn(*args)
            emit(event="result", call=name, result=getattr(result, "name", str(result)))
        except GimbalError as exc:
            emit(event="result", call=name, result=exc.result.name)

    def report(name: str, att: Any, **extra: Any) -> None:
        e = att.euler_angle_north
        emit(event="attitude", after=name, pitch_deg=e.pitch_deg, yaw_deg=e.yaw_deg, roll_deg=e.roll_deg, **extra)

    def off_deg(att: Any, pitch: float, yaw: float) -> float:
        """Angle between the reported boresight and (pitch, yaw), degrees."""
        e = att.euler_angle_north
        p0, y0, p1, y1 = (math.radians(v) for v in (e.pitch_deg, e.yaw_deg, pitch, yaw))
        c = math.sin(p0) * math.sin(p1) + math.cos(p0) * math.cos(p1) * math.cos(y0 - y1)
        return math.degrees(math.acos(max(-1.0, min(1.0, c))))

    def wait_attitude(name: str, target: Any, timeout_s: float = 30.0) -> None:
        """Report the attitude once within 0.5 deg of ``target()`` (pitch, yaw), or at the timeout."""
        end = time.monotonic() + timeout_s
        while True:
            att = gimbal.get_attitude(gid)
            want = target()
            off = off_deg(att, *want)
            if off < 0.5 or time.monotonic() > end:
                report(name, att, want_pitch_deg=want[0], want_yaw_deg=want[1], off_deg=off)
                return
            time.sleep(0.05)

    def roi_pointing() -> tuple[float, float]:
        """Where a gimbal on the aircraft now looks at the ROI on the ground (within its 60 deg tilt)."""
        pos = tel.position()
        e, n, u = pymap3d.geodetic2enu(roi_lat, roi_lon, pos.absolute_altitude_m - pos.relative_altitude_m,
                                       pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m)
        pitch = math.degrees(math.atan2(u, math.hypot(e, n)))
        return max(-90.0, min(-30.0, pitch)), math.degrees(math.atan2(e, n))

    call("take_control", gimbal.take_control, gid, ControlMode.PRIMARY)
    time.sleep(1.5)  # the next GIMBAL_MANAGER_STATUS (1 Hz) carries the new control
    cs = gimbal.get_control_status(gid)
    emit(event="control", mode=cs.control_mode.name, sysid=cs.sysid_primary_control,
         compid=cs.compid_primary_control)
    call("set_angles_once", gimbal.set_angles, gid, 0.0, -40.0, 120.0, GimbalMode.YAW_LOCK, SendMode.ONCE)
    wait_attitude("set_angles_once", lambda: (-40.0, 120.0))
    call("set_angles_too_high", gimbal.set_angles, gid, 0.0, 10.0, 0.0, GimbalMode.YAW_LOCK, SendMode.ONCE)
    time.sleep(1.0)  # refused: nothing may move (at 90 deg/s a second would show it)
    report("set_angles_too_high", gimbal.get_attitude(gid))
    call("set_angles_stream", gimbal.set_angles, gid, 0.0, -60.0, -100.0, GimbalMode.YAW_LOCK, SendMode.STREAM)
    wait_attitude("set_angles_stream", lambda: (-60.0, -100.0))
    call("set_roi_location", gimbal.set_roi_location, gid, roi_lat, roi_lon, 0.0)
    wait_attitude("set_roi_location", roi_pointing)
    call("release_control", gimbal.release_control, gid)
    emit(event="done")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 4:
        raise SystemExit("usage: python -m tests.helpers.mavsdk_gimbal URL LAT LON")
    raise SystemExit(main(sys.argv[1], float(sys.argv[2]), float(sys.argv[3])))
