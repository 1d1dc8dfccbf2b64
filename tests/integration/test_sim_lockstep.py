"""sim-vehicle --lockstep and --link over loopback UDP, with a pymavlink client acting as a
minimal lockstep ground station (handshake, release, wait for the ACK).

Nothing here waits on the wall clock for sim progress: every step waits for an ACK or a
message, with generous timeouts, so a loaded machine only makes the tests slower.
"""

from __future__ import annotations

import time

import pytest

from protocol.lockstep import HELD_TEXT, LOCKSTEP_COMMAND, release_message
from protocol.mavlink_codec import mavlink
from tests.helpers.determinism import assert_same_outcome
from tests.helpers.sim import MavClient, SimProcess

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]


def is_ack(m) -> bool:
    return m.get_type() == "COMMAND_ACK" and m.command == LOCKSTEP_COMMAND


def release(c: MavClient, ticks: int, decision: int = 0) -> list:
    """Send a release and return everything received up to and including its (ACCEPTED) ACK."""
    return c.release(ticks, decision)


def test_handshake_release_ack_then_held_with_notices() -> None:
    with SimProcess(count=1, speedup=0, args=["--lockstep"]) as sim:
        assert "lockstep=1" in sim.lines[-1]
        with MavClient(sim.vehicles[0], hello=False) as c:
            msgs = release(c, 0)
            assert [m.result_param2 for m in msgs if is_ack(m)] == [0]
            msgs = release(c, 50)
            times = [m.time_boot_ms for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
            assert times and max(times) == 1000  # sim time 1.0 s, sent before the ACK
            # held: heartbeats (wall clock) and the held notice, but no sim progress
            held = c.collect_until(lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith(HELD_TEXT),
                                   timeout_s=30.0)
            assert "t=1.0 s" in held[-1].text and held[-1].severity == mavlink.MAV_SEVERITY_NOTICE
            assert any(m.get_type() == "HEARTBEAT" for m in held)
            assert not [m for m in held if getattr(m, "time_boot_ms", 0) > 1000]
            assert not [m for m in held if is_ack(m)]
            msgs = release(c, 100, decision=1)  # and it moves again
            assert max(m.time_boot_ms for m in msgs if m.get_type() == "GLOBAL_POSITION_INT") == 2000
    res = sim.result
    assert res.done["lockstep"] == "1" and float(res.done["sim_time"]) == pytest.approx(2.0)
    assert res.stats[1]["releases"] == 3 and res.stats[1]["release_acks"] == 3


def test_a_free_running_sim_denies_a_release() -> None:
    with SimProcess(count=1, speedup=10) as sim, MavClient(sim.vehicles[0]) as c:
        c.mav.send(release_message(1, 50))
        ack = c.recv("COMMAND_ACK", 30.0, cond=is_ack)
        assert (ack.result, ack.result_param2) == (mavlink.MAV_RESULT_DENIED, 0)


ROLLS_DEG = [0, 25, 25, -20, -20, 10, 30, 30, -30, 0, 15, 15, -10, -25, 5, 20, 20, -15, 0, 10]


def scripted_run(tmp_path, speedup: float, name: str) -> bytes:
    """Two vehicles in GUIDED, one roll setpoint each per sim second, released a second at a time."""
    log = tmp_path / f"{name}.csv"
    with SimProcess(count=2, speedup=speedup,
                    args=["--lockstep", "--truth-log", str(log), "--duration", str(len(ROLLS_DEG))]) as sim:
        clients = [MavClient(v, hello=False) for v in sim.vehicles]
        try:
            for c in clients:
                release(c, 0)
                assert c.set_mode("GUIDED").result == mavlink.MAV_RESULT_ACCEPTED
            for k, roll in enumerate(ROLLS_DEG):
                for j, c in enumerate(clients):
                    c.send_roll(((-1) ** j) * roll * 3.141592653589793 / 180)
                    c.mav.send(release_message(c.vehicle.sysid, 50 * (k + 1), k))
                for c in clients:
                    c.recv("COMMAND_ACK", 60.0, cond=lambda m, k=k: is_ack(m) and m.result_param2 == 50 * (k + 1))
            res = sim.wait(60.0)
        finally:
            for c in clients:
                c.close()
    assert res.returncode == 0 and res.done["reason"] == "duration"
    assert all(s["setpoints_ok"] == len(ROLLS_DEG) for s in res.stats.values())
    return log.read_bytes()


def test_two_speedups_give_the_same_truth_log_bit_for_bit(tmp_path) -> None:
    fast, _ = assert_same_outcome(lambda: scripted_run(tmp_path, 0, "fast"), lambda: scripted_run(tmp_path, 8, "paced"),
                                  names=("speed-up 0", "speed-up 8"))
    assert fast.count(b"\n") == len(ROLLS_DEG) + 1  # header + one row per second


def test_link_loss_makes_seq_gaps_the_stats_count(tmp_path) -> None:
    with SimProcess(count=1, speedup=0, args=["--lockstep", "--seed", "5", "--link", "all:loss=0.3"]) as sim:
        with MavClient(sim.vehicles[0], hello=False) as c:
            msgs = release(c, 0)  # (the new peer's HEARTBEAT may be lost too)
            msgs += release(c, 500)  # 10 s of sim time; the ACK bypasses the loss
        res = sim.stop()
    seqs = [m.get_seq() for m in msgs]
    gaps = sum((b - a - 1) % 256 for a, b in zip(seqs, seqs[1:]))
    st = res.stats[1]
    # the client sent only releases (no uplink frames to lose): every drop is a downlink gap
    assert st["link_dropped"] == gaps
    assert gaps / (gaps + len(msgs)) == pytest.approx(0.3, abs=0.06)
    assert st["link_duplicated"] == st["link_delayed"] == 0


def test_the_pace_cap_counts_from_the_release_not_from_boot() -> None:
    """After a long hold, a release at --speedup 4 still takes >= span / 4 of wall time (a lower
    bound: a slow machine only makes it longer)."""
    with SimProcess(count=1, speedup=4, args=["--lockstep"]) as sim, MavClient(sim.vehicles[0], hello=False) as c:
        release(c, 0)
        c.collect_until(lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith(HELD_TEXT), timeout_s=30.0)
        t0 = time.monotonic()
        release(c, 100)  # 2 s of sim time
        assert time.monotonic() - t0 >= 2.0 / 4 - 0.02
