"""Sink-spec parsing and the pure geometry of the Rerun adapter."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.adapters.rerun_geometry import (
    attitude_quaternion_xyzw,
    covariance_ellipse,
    footprint_circle,
)
from gcs_planner.adapters.rerun_log import RerunLogger
from protocol.rerun_merge import part_path
from protocol.rerun_sinks import (
    DEFAULT_CONNECT_URL,
    RerunSinkError,
    has_display,
    parse_sink_spec,
    parse_sink_specs,
)


def test_parse_each_kind() -> None:
    assert parse_sink_spec("spawn").kind == "spawn"
    assert parse_sink_spec("connect").url == DEFAULT_CONNECT_URL
    assert parse_sink_spec("connect=rerun+http://127.0.0.1:9999/proxy").url == "rerun+http://127.0.0.1:9999/proxy"
    assert parse_sink_spec("save=out/run.rrd").path == Path("out/run.rrd")
    s = parse_sink_spec("serve")
    assert (s.grpc_port, s.web_port) == (9877, 9090)
    s = parse_sink_spec("serve=20001:20002")
    assert (s.grpc_port, s.web_port) == (20001, 20002)


@pytest.mark.parametrize("bad, words", [
    ("", "unknown sink"),
    ("viewer", "unknown sink"),
    ("spawn=1", "takes no argument"),
    ("connect=http://127.0.0.1:9876/proxy", "expected a URL"),
    ("connect=rerun+http://127.0.0.1:9876/x", "/proxy"),
    ("connect=rerun+http://127.0.0.1:99999/proxy", "bad port"),
    ("save=", "needs a file"),
    ("save=run.txt", ".rrd"),
    ("serve=abc", "not an integer"),
    ("serve=0", "out of range"),
    ("serve=5000:5000", "must differ"),
])
def test_bad_specs_are_clear_errors(bad: str, words: str) -> None:
    with pytest.raises(RerunSinkError, match=words.replace(".", r"\.").replace("+", r"\+")):
        parse_sink_spec(bad)


def test_combinations() -> None:
    specs = parse_sink_specs(["spawn", "save=a.rrd", "spawn", "connect", "serve"])
    assert [s.kind for s in specs] == ["spawn", "save", "connect", "serve"]
    with pytest.raises(RerunSinkError, match="given twice"):
        parse_sink_specs(["save=a.rrd", f"save={Path.cwd() / 'a.rrd'}"])
    with pytest.raises(RerunSinkError, match="same gRPC port"):
        parse_sink_specs(["spawn", "serve=9876:9090"])
    with pytest.raises(RerunSinkError, match="only one 'serve'"):
        parse_sink_specs(["serve", "serve=20001"])


def test_display_detection_and_part_names() -> None:
    assert not has_display({})
    assert has_display({"DISPLAY": ":0"}) and has_display({"WAYLAND_DISPLAY": "wayland-0"})
    assert part_path("out/run.rrd", "sim") == Path("out/run.sim.rrd")


def test_disabled_logger_is_a_noop() -> None:
    lg = RerunLogger.from_specs([], "rid")
    assert not lg.enabled and lg.notices == []
    lg.log_event(0.0, "x")
    lg.log_metrics(0.0, cost=1.0)
    lg.close()


def test_spawn_without_display_goes_on_with_a_notice(caplog: pytest.LogCaptureFixture) -> None:
    lg = RerunLogger.from_specs(["spawn"], "rid", env={})
    assert not lg.enabled  # spawn was the only sink and it was skipped, quickly
    assert any("no display" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, 1.0, -2.5])
def test_attitude_quaternion_heading_and_bank(yaw: float) -> None:
    q = np.array(attitude_quaternion_xyzw(0.3, 0.0, yaw))
    x, y, z, w = q
    rot = np.array([  # rotation matrix of a unit quaternion [x, y, z, w]
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    fwd, left = rot @ [1, 0, 0], rot @ [0, 1, 0]
    # NED yaw from north clockwise -> ENU forward (sin yaw, cos yaw); right bank lifts the left wing.
    np.testing.assert_allclose(fwd, [math.sin(yaw), math.cos(yaw), 0.0], atol=1e-12)
    assert left[2] == pytest.approx(math.sin(0.3))


def test_covariance_ellipse_axes() -> None:
    half, q = covariance_ellipse(np.array([[1.0, 0.0], [0.0, 9.0]]))
    np.testing.assert_allclose(half, [6.0, 2.0])  # 2 sigma: major 2*3 along north
    ang = 2 * math.atan2(q[2], q[3])
    assert abs(abs(ang) - math.pi / 2) < 1e-9
    c = np.array([[5.0, 4.0], [4.0, 5.0]])  # eigen 9 along (1,1), 1 along (1,-1)
    half, q = covariance_ellipse(c, k_sigma=1.0)
    np.testing.assert_allclose(half, [3.0, 1.0])
    ang = 2 * math.atan2(q[2], q[3]) % math.pi
    assert ang == pytest.approx(math.pi / 4)


def test_footprint_circle_radius() -> None:
    c = footprint_circle(100.0, -50.0, 30.0)
    np.testing.assert_allclose(np.hypot(c[:, 0] - 100.0, c[:, 1] + 50.0), 30.0)
    np.testing.assert_allclose(c[0], c[-1])
