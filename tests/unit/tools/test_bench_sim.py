"""tools.bench_sim's frame counter: header-only parsing of MAVLink v1/v2, signed, batched."""

from __future__ import annotations

from pymavlink.dialects.v10 import common as v1
from pymavlink.dialects.v20 import common as v2

from tools.bench.sim import BenchResult, FrameCounter, render


def enc2(sysid: int, msg: object, key: bytes | None = None) -> bytes:
    m = v2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        m.signing.secret_key = key
        m.signing.link_id = 0
        m.signing.timestamp = 1
        m.signing.sign_outgoing = True
    return msg.pack(m)


def test_counts_per_vehicle_and_type_and_tracks_sim_clock() -> None:
    c = FrameCounter()
    att = v2.MAVLink_attitude_message(123456, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0)
    hb = v2.MAVLink_heartbeat_message(1, 3, 129, 12, 4, 3)
    c.feed(enc2(1, att))
    c.feed(enc2(2, hb) + enc2(2, att, key=b"k" * 32) + enc2(2, hb))  # several frames, one signed
    c.feed(v1.MAVLink_heartbeat_message(1, 3, 129, 12, 4, 3).pack(v1.MAVLink(None, srcSystem=3)))
    c.feed(enc2(4, v2.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0)))  # payload trimmed to 1 byte
    assert c.counts == {(1, 30): 1, (2, 0): 2, (2, 30): 1, (3, 0): 1, (4, 30): 1}
    assert c.sim_ms == {1: 123456, 2: 123456, 4: 0}
    assert c.bad == 0 and c.datagrams == 4
    c.feed(b"\x00garbage")
    c.feed(enc2(1, att)[:-3])  # truncated
    assert c.bad == 2 and c.counts[(1, 30)] == 1


def test_render_contains_every_fleet_and_message() -> None:
    r = BenchResult(n=10, window_s=30.0, rtf_mean=1.0, rtf_min=0.99, run_rtf=1.0, cpu_per_vehicle_pct=0.5,
                    cpu_total_pct=5.0, rates_mean={0: 1.0, 30: 9.9}, rates_min={0: 1.0, 30: 9.8})
    text = render([r], {"cpu": "X", "logical_cores": 2, "python": "3.11", "loadavg": (0.1, 0.2, 0.3)}, "cmd")
    assert "| 10 | 1.000 (0.990) |" in text and "| 0 | - | 0/10 |" in text
    assert "| ATTITUDE | 10 | 9.90 (9.80) |" in text and "| HEARTBEAT | 1 | 1.00 (1.00) |" in text
