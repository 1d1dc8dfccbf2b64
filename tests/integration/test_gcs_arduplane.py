"""The ground station flying bare ArduPlane SITL (no cotrack world, no camera), and its failsafes.

Three planes of urban1 are started and taken off by tools.ardupilot at speed-up 4 and handed
over loitering in GUIDED (once, shared by the tests, in this order):

1. ``gcs-planner --vehicles tcp:...`` brings them up over SERIAL1 (no camera component: each is
   flown in the search, said once), engages GUIDED, streams setpoints for 60 s of sim time and
   ends with a summary: every vehicle engaged and never out of GUIDED, setpoint gaps under
   ArduPlane's 3 s, the true closest approach of the reported tracks >= 50 m.
2. One autopilot killed and restarted on the same instance number: the ground station marks it
   lost, keeps it in the plan as an obstacle, does not command it while it is on the ground,
   and engages it again once it has taken off.
3. The ground station killed (SIGKILL): the plane's forced roll expires and it loiters, still
   in GUIDED, around the last DO_REPOSITION point the ground station sent
   (POSITION_TARGET_GLOBAL_INT over SERIAL2).

Skipped in one line without a binary, failed under ``CI=true`` (tests.helpers.arduplane). Waits
are on the autopilots' clocks or on lines of the ground station, bounded in wall time.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time

import pytest

from gcs_planner.fleet.obstacles import LOST_POINT_SYSID_BASE
from protocol.arduplane import MODE_GUIDED
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink
from tests.helpers.arduplane import arduplane_binary, skip_module_without_arduplane  # noqa: F401
from tests.helpers.gcs import Proc, read_summary, read_tlog
from tools.ardupilot.allocation import lease_instance
from tools.ardupilot.instances import SitlInstance
from tools.ardupilot.launch import plan_launch
from tools.ardupilot.link import SitlLink
from tools.ardupilot.takeoff import TakeoffAbortedError, VehicleHandle, take_off
from uavworld.map import load_map

skip_module_without_arduplane()

pytestmark = [pytest.mark.integration, pytest.mark.timeout(900)]

SPEEDUP = 4.0
MIN_SEPARATION_M = 50.0


@pytest.fixture(scope="module")
def fleet(arduplane_binary, tmp_path_factory):  # noqa: F811 (the fixture imported above)
    """Three ArduPlanes of urban1 loitering in GUIDED: (plan, fleet)."""
    plan = plan_launch("urban1", 3, arduplane=arduplane_binary)
    t0 = time.monotonic()
    with plan.fleet(tmp_path_factory.mktemp("ap"), SPEEDUP) as f:
        results = plan.take_off(f)
        print(f"\ntake-off of 3: {time.monotonic() - t0:.1f} s wall; {results}")
        yield plan, f


def _gcs(fleet, tmp_path, duration_s: float, *extra: str) -> Proc:
    urls = ",".join(inst.url(1) for inst in fleet.instances)
    args = [sys.executable, "-m", "gcs_planner", "--scenario", "urban1", "--vehicles", urls,
            "--duration", str(duration_s), "--summary", str(tmp_path / "run.json"), "--tlog",
            str(tmp_path / "run.tlog"), "--max-evals", "300", "--idle-exit", "30", "--log-level", "INFO", *extra]
    proc = Proc(args, "gcs-planner")
    proc.wait_line("gcs-planner: ", 120.0)
    return proc


class Observer:
    """SERIAL2 of one vehicle read in a thread: (sim time, message) of everything it sends."""

    def __init__(self, inst: SitlInstance) -> None:
        self.link = SitlLink(inst.ports.serial2, inst.sysid, speedup=SPEEDUP)
        for mid, hz in ((mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 4.0), (mavlink.MAVLINK_MSG_ID_HEARTBEAT, 2.0),
                        (mavlink.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, 2.0)):
            self.link.set_message_interval(mid, hz)
        self.got: list[tuple[float, object]] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msgs = self.link.pump(0.05)
            self.link.heartbeat_if_due()
            now = self.link.sim_time_s()
            if now is not None:
                with self._lock:
                    self.got += [(now, m) for m in msgs]

    def now(self) -> float:
        t = self.link.sim_time_s()
        return -math.inf if t is None else t

    def wait_sim(self, sim_s: float, timeout_s: float = 120.0) -> None:
        deadline, start = time.monotonic() + timeout_s, None
        while time.monotonic() < deadline:
            t = self.link.sim_time_s()
            if t is not None:
                start = t if start is None else start
                if t - start >= sim_s:
                    return
            time.sleep(0.05)
        raise AssertionError(f"{sim_s} s of sim time did not pass within {timeout_s} s")

    def of(self, kind: str, t_min: float = -math.inf) -> list[tuple[float, object]]:
        with self._lock:
            return [(t, m) for t, m in self.got if t >= t_min and m.get_type() == kind]

    def close(self) -> None:
        self._stop.set()
        self._t.join(5)
        self.link.close()


def _enu(origin: GeoOrigin, msg) -> tuple[float, float]:
    lat, lon = (msg.lat_int, msg.lon_int) if hasattr(msg, "lat_int") else (msg.lat, msg.lon)  # degE7
    e, n, _ = origin.geodetic_to_enu(lat * 1e-7, lon * 1e-7, 0.0)
    return float(e), float(n)


def _origin() -> GeoOrigin:
    o = load_map("urban1").origin
    return GeoOrigin(o.lat_deg, o.lon_deg, o.alt_m)


def test_1_gcs_flies_bare_arduplane_in_guided(fleet, tmp_path):
    _, f = fleet
    gcs = _gcs(f, tmp_path, 60.0, "--timeout", "400")
    try:
        assert gcs.wait(450) == 0, gcs.output()
    finally:
        gcs.stop()
    s = read_summary(tmp_path / "run.json")
    print("\n" + "\n".join(ln for ln in gcs.lines if ln.startswith("  ") or "cotrack gcs-planner" in ln))
    assert s["exit_reason"] == "duration reached", gcs.output()
    assert s["run_span_s"] == pytest.approx(60.0, abs=1.0)
    assert s["vehicles_lost"] == [] and not [e for e in s["events"] if e["kind"] == "pilot"], s["events"]
    for v in s["vehicles"]:
        assert v["state"] == "active" and v["bringup_error"] is None, v
        assert v["camera"]["component"] is None and v["camera"]["source"] == "none"
        assert v["airspeed_mps"] == pytest.approx(30.0) and v["roll_limit_deg"] == pytest.approx(45.0)
        assert v["transport"]["kind"] == "tcp" and v["transport"]["connects"] >= 1
        assert 0 < v["max_setpoint_gap_sim_ms"] < 3000.0, v
        assert v["fallback"]["repositions_sent"] >= 10 and v["fallback"]["acks"].get("MAV_RESULT_ACCEPTED", 0) >= 5, v
    for sysid in (1, 2, 3):  # said once per vehicle: one log line, one line of the printed summary
        said = [ln for ln in gcs.lines if f"uav{sysid}: no camera component" in ln]
        assert len(said) == 2 and sum(ln.startswith("  ") for ln in said) == 1, said
    # 10 Hz of sim time is asked for; on a loaded machine fewer go out, what matters is the gaps above.
    # At x4 a decision has 250 ms of wall time: under load some sample times are skipped (38
    # decisions of 60 at load 6, p50 347 ms), and every one is accounted for as made or skipped.
    assert s["decisions"] >= 15 and s["decisions"] + s["skipped_decisions"] >= 55, s
    assert s["setpoints_sent"] > 3 * 60 * 2
    assert s["min_separation_m"] is not None and s["min_separation_m"] >= MIN_SEPARATION_M, s["min_separation_at"]
    # every autopilot heartbeat after its engagement shows GUIDED
    msgs = read_tlog(tmp_path / "run.tlog")
    for sysid in (1, 2, 3):
        first_sp = next(i for i, m in enumerate(msgs) if m.get_type() == "SET_ATTITUDE_TARGET" and m.target_system == sysid)
        modes = {m.custom_mode for m in msgs[first_sp:]
                 if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid and m.get_srcComponent() == 1}
        assert modes == {MODE_GUIDED}, (sysid, modes)


def test_2_a_restarted_autopilot_is_lost_avoided_not_commanded_on_the_ground_and_engaged_again(fleet, tmp_path):
    plan, f = fleet
    k = 1  # vehicle sysid 2
    gcs = _gcs(f, tmp_path, 400.0, "--timeout", "600")
    try:
        gcs.wait_line("uav2: engaging -> active", 240.0, contains=True)
        gcs.wait_line("first decision at", 120.0, contains=True)
        old = f.instances[k]
        number, home, sysid = old.instance, old.home, old.sysid
        old._signal_group(signal.SIGKILL)  # the autopilot dies
        old.stop()  # reaped; its instance number released
        t_kill = time.time()
        gcs.wait_line("uav2: active -> lost", 60.0, contains=True)
        time.sleep(3.0)  # the others fly on without it (its obstacle in their plan) for 12 s of sim time
        new = SitlInstance(binary=old.binary, lease=lease_instance(number, number), sysid=sysid, home=home,
                           speedup=SPEEDUP, defaults=old.defaults, log_path=old.log_path.with_suffix(".restart.log"))
        f.instances[k] = new.start()
        t_restart = time.time()
        gcs.wait_line("uav2: not flying", 120.0, contains=True)  # heard again: on the ground, disarmed
        abort = threading.Event()
        handle = VehicleHandle(plan.targets()[k], new.ports.serial2, lambda: new.running)
        th = threading.Thread(target=lambda: _take_off(handle, abort), daemon=True)
        th.start()
        try:
            gcs.wait_line("uav2: flying now", 400.0, contains=True)
            t_flying = time.time()
            gcs.wait_line("vehicle 2 regained", 120.0, contains=True)
        finally:
            abort.set()  # the ground station has it: the launcher's settle check is moot
            th.join(30)
        time.sleep(4.0)  # it is flown again for 16 s of sim time
    finally:
        gcs.p.send_signal(signal.SIGINT)
        assert gcs.wait(60) == 0, gcs.output()
    s = read_summary(tmp_path / "run.json")
    assert s["vehicles_lost"] == [2] and s["vehicles_regained"] == [2], s["events"]
    assert [v["state"] for v in s["vehicles"]] == ["active"] * 3
    assert s["vehicles"][k]["transport"]["connects"] >= 2  # TCP reconnected to the new process
    kinds = [e["kind"] for e in s["events"] if e["sysid"] == 2]
    assert kinds.index("lost") < kinds.index("waiting_airborne") < kinds.index("regained"), kinds
    lost = next(e for e in s["events"] if e["kind"] == "lost")
    rows = s["extra"]["decision_log"]  # t_s on the fleet clock (vehicle 1's), as the events
    during = [r for r in rows if lost["t_s"] + 1.0 < r["t_s"] < lost["t_s"] + 20.0]
    lost_rows = range(LOST_POINT_SYSID_BASE + 200, LOST_POINT_SYSID_BASE + 300)  # its predicted obstacle rows
    assert during and all(any(i in lost_rows for i in r["sysids"]) for r in during), during[:3]
    msgs = read_tlog(tmp_path / "run.tlog")

    def commands_2(m) -> bool:
        kind = m.get_type()
        if m.get_srcSystem() != 255 or getattr(m, "target_system", None) != 2:
            return False
        return kind in ("SET_ATTITUDE_TARGET", "COMMAND_INT") or (
            kind == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE)

    # every command to it after the restart went to a vehicle whose last heartbeat said armed and
    # in flight (and, for the mode change, not taking off): never to it on the ground
    last_hb, after_restart = None, []
    for m in msgs:
        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2 and m.get_srcComponent() == 1:
            last_hb = m
        elif m._timestamp >= t_restart and commands_2(m):
            after_restart.append((m, last_hb))
    assert after_restart and all(m._timestamp > t_flying - 5.0 for m, _ in after_restart)
    for m, hb in after_restart:
        armed = bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        assert armed and hb.system_status == mavlink.MAV_STATE_ACTIVE, (m, hb)
        assert m.get_type() != "COMMAND_LONG" or hb.custom_mode != mavlink.PLANE_MODE_TAKEOFF, (m, hb)
    # the others kept clear of where it was last known (its lost-vehicle prediction), >= 50 m
    origin = _origin()
    pos = {sid: [(m._timestamp, m) for m in msgs if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == sid]
           for sid in (1, 2, 3)}
    last2 = [m for t, m in pos[2] if t < t_kill][-1]
    p2 = _enu(origin, last2)
    for sid in (1, 3):
        d = min(math.dist(_enu(origin, m), p2) for t, m in pos[sid] if t_kill + 1 < t < t_restart)
        print(f"\nuav{sid} came within {d:.0f} m of uav2's last known position while it was lost")
        assert d >= MIN_SEPARATION_M, (sid, d)
    print(f"restart: lost at {lost['t_s']:.1f} s, waiting on the ground from "
          f"{next(e['t_s'] for e in s['events'] if e['kind'] == 'waiting_airborne'):.1f} s, regained at "
          f"{next(e['t_s'] for e in s['events'] if e['kind'] == 'regained'):.1f} s; min separation "
          f"{s['min_separation_m']:.1f} m")
    assert s["min_separation_m"] >= MIN_SEPARATION_M, s["min_separation_at"]


def _take_off(handle: VehicleHandle, abort: threading.Event) -> None:
    try:
        take_off([handle], speedup=SPEEDUP, abort=abort)
    except TakeoffAbortedError:
        pass


def test_3_gcs_killed_the_plane_loiters_at_the_last_fallback_point(fleet, tmp_path):
    plan, f = fleet
    inst = f.instances[0]
    obs = Observer(inst)
    gcs = _gcs(f, tmp_path, 400.0, "--timeout", "600")
    try:
        gcs.wait_line("uav1: engaging -> active", 240.0, contains=True)
        gcs.wait_line("first decision at", 120.0, contains=True)
        obs.wait_sim(20.0)  # it flies the plan, the fallback point following it
        gcs.p.kill()  # the ground station dies: no setpoint, no reposition, no heartbeat any more
        gcs.p.wait(30)
        t_kill = obs.now()
        obs.wait_sim(45.0)  # 3 s of forced roll, the way to the point, more than a turn round it
    finally:
        gcs.stop()
        obs.close()
    targets = obs.of("POSITION_TARGET_GLOBAL_INT")
    assert targets, "no POSITION_TARGET_GLOBAL_INT from ArduPlane"
    origin = _origin()
    before = [(t, _enu(origin, m)) for t, m in targets if t < t_kill]
    after = [(t, _enu(origin, m)) for t, m in targets if t > t_kill + 1.0]
    assert len({(round(p[0]), round(p[1])) for _, p in before}) >= 3  # the ground station moved it
    point = after[-1][1]
    assert all(math.dist(p, point) < 1.0 for _, p in after)  # nobody moves it any more
    handed_over = (plan.vehicles[0].loiter_x_m, plan.vehicles[0].loiter_y_m)
    assert math.dist(point, handed_over) > 10.0  # not the old hand-over point
    modes = {m.custom_mode for _, m in obs.of("HEARTBEAT", t_kill) if m.get_srcComponent() == 1}
    assert modes == {MODE_GUIDED}, modes
    radius = plan.setup.loiter_radius_m
    late_t = [t for t, m in obs.of("GLOBAL_POSITION_INT", t_kill + 30.0)]
    late = [_enu(origin, m) for t, m in obs.of("GLOBAL_POSITION_INT", t_kill + 30.0)]
    assert len(late) >= 20
    dists = [math.dist(p, point) for p in late]
    print(f"\nGS killed at t={t_kill:.1f} s (vehicle 1's clock); the last fallback point {point[0]:.0f}, "
          f"{point[1]:.0f} m is {math.dist(point, handed_over):.0f} m from the hand-over point; "
          f"{t_kill + 30:.0f}-{late_t[-1]:.0f} s: {min(dists):.0f}-{max(dists):.0f} m from it (radius {radius:.0f} m), "
          f"modes {sorted(modes)}")
    assert max(dists) <= radius + 80.0, (min(dists), max(dists), radius)
