"""Real MAVProxy attached while the ground station flies: on a vehicle's own port and via --out."""

from __future__ import annotations

import pytest

from tests.helpers.gcs import read_summary, read_tlog, start_planner, start_sim
from tests.helpers.interop import MavproxyProcess
from tests.helpers.net import free_udp_block

pytestmark = [pytest.mark.integration, pytest.mark.interop]


def test_mavproxy_on_own_port_and_through_the_router(tmp_path):
    base = free_udp_block(3)
    out_port = free_udp_block(1)
    summary, tlog = tmp_path / "run.json", tmp_path / "run.tlog"
    gcs = start_planner(base, method="lgvf", max_evals=None, extra=[
        "--out", f"udp:127.0.0.1:{out_port}", "--duration", "60", "--summary", str(summary),
        "--tlog", str(tlog), "--timeout", "150"])
    sim = start_sim(base, speedup=2, duration_s=90)
    try:
        with MavproxyProcess(f"udpin:127.0.0.1:{out_port}", tmp_path / "mp_router", modules="param,mode") as routed, \
                MavproxyProcess(f"udpout:127.0.0.1:{base + 10}", tmp_path / "mp_own", modules="param,mode") as own:
            own.wait_for(r"Detected vehicle 2:1", 60)
            own.wait_for(r"\bMode GUIDED\b|^GUIDED>", 30)  # the planner flies it
            mark = own.send("param fetch SYSID_THISMAV")
            own.wait_for(r"SYSID_THISMAV\s*=?\s*2(\.0+)?\b", 20, since=mark)
            for sysid in (1, 2, 3):  # the router shows the whole fleet to one MAVProxy
                routed.wait_for(rf"Detected vehicle {sysid}:1", 60)
        assert gcs.wait(150) == 0, gcs.output()
    finally:
        sim.stop()
        gcs.stop()
    s = read_summary(summary)
    assert all(v["state"] == "active" for v in s["vehicles"])
    assert not s["events"]  # MAVProxy's presence is no takeover and no loss
    sp = [m for m in read_tlog(tlog) if m.get_type() == "SET_ATTITUDE_TARGET" and m.target_system == 2]
    assert sp and max(m.time_boot_ms for m in sp) / 1000.0 > 50.0  # still commanding vehicle 2 at the end
