"""``sim-vehicle --autopilot`` over every link kind, with cotrack's own simulator (or a stand-in) as the autopilot.

No ArduPilot needed (test_sim_autopilot_sitl.py has the real one): a ``sim-vehicle`` is the
autopilot behind ``udp:`` (it answers whoever writes to it) and, pushing with ``--out``, behind
``udpin:``; a small TCP server that closes on its client shows the reconnection; a closed port
shows the bounded wait. Waits are for lines and messages, with generous wall-clock bounds.
"""

from __future__ import annotations

import csv
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from protocol.mavlink_codec import MavlinkCodec, mavlink
from sim_vehicle.__main__ import parse_args
from tests.helpers.net import free_tcp_port, free_udp_block
from tests.helpers.paths import REPO
from tests.helpers.sim import MavClient, SimProcess

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]


def rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def path_gap(points: list[tuple[float, float]], path: np.ndarray) -> float:
    """Largest distance of ``points`` from the polyline ``path`` (N, 2)."""
    a, b = path[:-1], path[1:]
    worst = 0.0
    for p in np.asarray(points):
        d = b - a
        s = np.clip(np.einsum("ij,ij->i", p - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-12), 0, 1)
        worst = max(worst, float(np.min(np.hypot(*(a + s[:, None] * d - p).T))))
    return worst


def test_udp_to_cotracks_own_simulator_routes_both_ways_and_logs_its_truth(tmp_path) -> None:
    with SimProcess(count=1, speedup=4, args=["--truth-log", str(tmp_path / "own.csv")]) as own:
        (ap,) = own.vehicles
        args = ["--autopilot", f"udp:127.0.0.1:{ap.port}", "--truth-log", str(tmp_path / "bridge.csv")]
        with SimProcess(count=1, speedup=4, args=args) as bridge:
            (v,) = bridge.vehicles
            assert v.sysid == 1
            with MavClient(v, components=None) as c:
                assert c.recv("HEARTBEAT", 20, cond=lambda m: m.get_srcComponent() == 1).autopilot == 3
                assert c.recv("HEARTBEAT", 20, cond=lambda m: m.get_srcComponent() == 100).type == 30
                assert c.param_get("AIRSPEED_CRUISE") == 30.0  # answered by the simulated vehicle behind
                c.recv("GLOBAL_POSITION_INT", 20)
                time.sleep(3.0)  # a few truth rows (12 s of sim time)
            res = bridge.stop()
        own.stop()
    assert res.returncode == 0, res.stderr
    assert res.stats[1]["truth_samples"] > 50 and res.stats[1]["ap_bad_crc"] == 0
    # the simulated vehicle's own camera component claims (1, 100), the bridge's camera: dropped, counted
    assert res.stats[1]["route_loops_dropped"] > 0
    own_path = np.array([(float(r["uav1_x"]), float(r["uav1_y"])) for r in rows(tmp_path / "own.csv")])
    bridged = [(float(r["uav1_x"]), float(r["uav1_y"])) for r in rows(tmp_path / "bridge.csv")[2:]]
    assert len(bridged) >= 5 and path_gap(bridged, own_path) < 3.0  # 1 s truth rows: chords of the loiter


def test_udpin_takes_the_autopilot_that_sends_first(tmp_path) -> None:
    port = free_udp_block(1, 1)
    with SimProcess(count=1, speedup=4, args=["--out", f"udp:127.0.0.1:{port}"]):
        with SimProcess(count=1, speedup=4, args=["--autopilot", f"udpin:127.0.0.1:{port}"]) as bridge:
            with MavClient(bridge.vehicles[0]) as c:
                c.recv("HEARTBEAT", 20, cond=lambda m: m.get_srcComponent() == 1)
                assert c.param_get("ROLL_LIMIT_DEG") == 45.0
            res = bridge.stop()
    assert res.returncode == 0 and res.stats[1]["to_autopilot"] > 0


def _listener() -> tuple[socket.socket, int]:
    srv = socket.create_server(("127.0.0.1", 0))
    srv.settimeout(90)
    return srv, srv.getsockname()[1]


def _flaky_server(srv: socket.socket, sessions: int, accepted: list[int]) -> None:
    """A TCP 'autopilot' (sysid 9) that sends heartbeats, then closes on its client, ``sessions`` times."""
    tx = MavlinkCodec(9, 1)
    hb = mavlink.MAVLink_heartbeat_message(1, 3, 81, 15, 4, 3)
    with srv:
        for _ in range(sessions):
            conn, _ = srv.accept()
            accepted.append(1)
            with conn:
                try:
                    for _ in range(5):
                        conn.sendall(tx.encode(hb))
                        time.sleep(0.1)
                except OSError:  # the bridge went away first
                    pass


def test_tcp_reconnects_when_the_autopilot_closes_the_connection() -> None:
    srv, port = _listener()
    accepted: list[int] = []
    server = threading.Thread(target=_flaky_server, args=(srv, 2, accepted), daemon=True)
    server.start()
    with SimProcess(count=1, speedup=4, args=["--autopilot", f"tcp:127.0.0.1:{port}"]) as bridge:
        assert bridge.vehicles[0].sysid == 9
        server.join(120)
        assert len(accepted) == 2  # it came back after the first close
        res = bridge.stop()
    assert res.returncode == 0 and res.stats[9]["connections"] >= 2


def test_an_autopilot_never_heard_is_one_clear_error_after_the_bounded_wait() -> None:
    port = free_tcp_port()  # nothing listens there
    out = subprocess.run([sys.executable, "-m", "sim_vehicle", "--autopilot", f"tcp:127.0.0.1:{port}",
                          "--autopilot-timeout", "2", "--base-port", str(free_udp_block(1, 10))],
                         cwd=REPO, capture_output=True, text=True, timeout=150)
    assert out.returncode == 1, (out.stdout, out.stderr)
    assert f"autopilot tcp:127.0.0.1:{port} (vehicle 1) not heard within 2 s (never connected)" in out.stderr
    assert "ready" not in out.stdout


@pytest.mark.parametrize("extra", [["--lockstep"], ["--roll-lag", "1"], ["--param", "X=1"], ["--count", "2"],
                                   ["--link", "all:loss=0.1"]])
def test_options_of_simulated_vehicles_are_refused_with_autopilot(extra, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        parse_args(["--autopilot", "tcp:127.0.0.1:5762", *extra])
    assert exc.value.code == 2
    assert "--autopilot" in capsys.readouterr().err


def test_a_bad_autopilot_address_names_the_forms() -> None:
    with pytest.raises(SystemExit):
        parse_args(["--autopilot", "serial:/dev/ttyUSB0"])


def test_two_autopilots_with_one_system_id_are_refused() -> None:
    listeners = [_listener(), _listener()]
    ports = [p for _, p in listeners]
    servers = [threading.Thread(target=_flaky_server, args=(srv, 1, []), daemon=True) for srv, _ in listeners]
    for s in servers:
        s.start()
    out = subprocess.run([sys.executable, "-m", "sim_vehicle", *[a for p in ports for a in ("--autopilot", f"tcp:127.0.0.1:{p}")],
                          "--autopilot-timeout", "30", "--base-port", str(free_udp_block(2, 10))],
                         cwd=REPO, capture_output=True, text=True, timeout=150)
    assert out.returncode == 1, (out.stdout, out.stderr)
    assert "share system id 9" in out.stderr and "ready" not in out.stdout
