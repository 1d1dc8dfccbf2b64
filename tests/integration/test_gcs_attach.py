"""Other tools attached while the planner flies: through the router (--out) and directly.

- ``--out``: a pymavlink client listening there sees every vehicle under its own system id,
  and a PARAM_REQUEST_READ it sends to sysid 2 is answered by vehicle 2 (and a broadcast by all).
- Direct attach + pilot takeover: a client on vehicle 2's own port switches it to LOITER; the
  planner stops commanding it (no setpoints, no mode change) and takes it up again once the
  client hands it back to GUIDED.
"""

from __future__ import annotations

import os
import time

import pytest

from tests.helpers.gcs import read_summary, read_tlog, start_planner, start_sim
from tests.helpers.net import free_udp_block

pytestmark = pytest.mark.integration

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

GUIDED, LOITER = 15, 12


def _recv(conn, pred, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(blocking=True, timeout=0.2)
        if m is not None and m.get_type() != "BAD_DATA" and pred(m):
            return m
    return None


def _param_read(conn, target: int, name: str) -> None:
    conn.mav.param_request_read_send(target, 1, name.encode(), -1)


def test_router_shows_every_vehicle_and_delivers_by_target_system(tmp_path):
    base = free_udp_block(3)
    out_port = free_udp_block(1)
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{out_port}", source_system=250, source_component=190)
    summary = tmp_path / "run.json"
    gcs = start_planner(base, method="lgvf", max_evals=None,
                        extra=["--out", f"udp:127.0.0.1:{out_port}", "--duration", "30",
                               "--summary", str(summary), "--timeout", "90"])
    sim = start_sim(base, speedup=4, duration_s=60)
    try:
        seen: set[int] = set()
        deadline = time.monotonic() + 30
        while seen != {1, 2, 3} and time.monotonic() < deadline:
            m = _recv(client, lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 1.0)
            if m is not None:
                seen.add(m.get_srcSystem())
        assert seen == {1, 2, 3}, f"router delivered heartbeats of {seen}"

        def answer(target: int, expect_src: set[int]) -> set[int]:
            got: set[int] = set()
            for _ in range(10):  # UDP: retry until answered
                _param_read(client, target, "SYSID_THISMAV")
                m = _recv(client, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SYSID_THISMAV", 1.0)
                while m is not None:
                    assert int(round(m.param_value)) == m.get_srcSystem()
                    got.add(m.get_srcSystem())
                    m = _recv(client, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SYSID_THISMAV", 0.3)
                if got >= expect_src:
                    break
            return got

        assert answer(2, {2}) == {2}  # addressed: only vehicle 2 answers
        assert answer(0, {1, 2, 3}) == {1, 2, 3}  # broadcast: every vehicle
        assert gcs.wait(120) == 0, gcs.output()
    finally:
        client.close()
        sim.stop()
        gcs.stop()
    s = read_summary(summary)
    router = s["extra"]["routers"][0]
    assert router["to_client"] > 100 and router["from_client"] >= 2
    assert s["setpoints_sent"] > 0 and s["decisions"] > 10


def test_pilot_takeover_on_the_vehicles_own_port_is_left_alone_then_resumed(tmp_path):
    base = free_udp_block(3)
    summary, tlog = tmp_path / "run.json", tmp_path / "run.tlog"
    gcs = start_planner(base, method="lgvf", max_evals=None,
                        extra=["--duration", "50", "--summary", str(summary), "--tlog", str(tlog),
                               "--timeout", "120"])
    sim = start_sim(base, speedup=4, duration_s=100)
    pilot = mavutil.mavlink_connection(f"udpout:127.0.0.1:{base + 10}", source_system=254, source_component=190)
    try:
        def hb_mode(mode: int, timeout_s: float = 30.0):
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                pilot.mav.heartbeat_send(6, 8, 0, 0, 4)  # we are a GCS too; the vehicle answers every peer
                m = _recv(pilot, lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2
                          and m.get_srcComponent() == 1, 1.0)
                if m is not None and m.custom_mode == mode:
                    return m
            return None

        assert hb_mode(GUIDED) is not None, "planner never put vehicle 2 in GUIDED"
        _param_read(pilot, 2, "SYSID_THISMAV")  # a second GCS on the own port is served too
        assert _recv(pilot, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SYSID_THISMAV", 5.0)
        time.sleep(2.0)  # let the planner fly a few decisions first (4x: ~8 s sim)
        pilot.mav.command_long_send(2, 1, 176, 0, 1, LOITER, 0, 0, 0, 0, 0)
        assert hb_mode(LOITER) is not None
        time.sleep(3.0)  # ~12 s of sim time in the pilot's hands
        assert hb_mode(LOITER, 2.0) is not None, "the planner took vehicle 2 back from the pilot"
        pilot.mav.command_long_send(2, 1, 176, 0, 1, GUIDED, 0, 0, 0, 0, 0)
        assert hb_mode(GUIDED) is not None
        assert gcs.wait(120) == 0, gcs.output()
    finally:
        pilot.close()
        sim.stop()
        gcs.stop()
    s = read_summary(summary)
    ev = [(e["kind"], e["sysid"]) for e in s["events"]]
    assert ("pilot", 2) in ev and ("handed_back", 2) in ev, s["events"]
    t_pilot = next(e["t_s"] for e in s["events"] if e["kind"] == "pilot")
    t_back = next(e["t_s"] for e in s["events"] if e["kind"] == "handed_back")
    assert t_back - t_pilot > 5.0
    # planned around: in the pilot's hands vehicle 2 stays in the plan as an obstacle
    window = [r for r in s["extra"]["decision_log"] if t_pilot + 1.5 < r["t_s"] < t_back - 1.5]
    assert window and all(2 in r["sysids"] for r in window)
    msgs = read_tlog(tlog)
    sp2 = [m.time_boot_ms / 1000.0 for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET" and m.target_system == 2]
    during = [t for t in sp2 if t_pilot + 0.5 < t < t_back - 0.5]
    assert not during, f"setpoints sent to vehicle 2 while the pilot had it: {during[:5]}"
    assert any(t > t_back + 1.0 for t in sp2), "setpoints did not resume after the hand-back"
    assert any(t < t_pilot for t in sp2)
    # the others kept flying through the takeover
    for other in (1, 3):
        ts = [m.time_boot_ms / 1000.0 for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET"
              and m.target_system == other]
        assert any(t_pilot + 1 < t < t_back - 1 for t in ts)
    # no mode fight: the planner asked vehicle 2 for GUIDED only during its bring-up
    set_modes = [m for m in msgs if m.get_type() == "COMMAND_LONG" and m.command == 176
                 and m.target_system == 2 and m.get_srcSystem() == 255 and m.get_srcComponent() == 190]
    assert len(set_modes) == 1
