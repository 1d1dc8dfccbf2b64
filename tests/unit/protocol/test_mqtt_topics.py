"""MQTT URL parsing, topic names, payload encoding and command validation (pure)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gcs_planner.contract import UavObs
from protocol.mqtt_topics import (
    CommandError,
    MqttUrlError,
    Topics,
    encode,
    estimate_payload,
    metrics_payload,
    parse_command,
    parse_mqtt_url,
    state_payload,
)


def test_parse_urls() -> None:
    u = parse_mqtt_url("mqtt://127.0.0.1:18883")
    assert (u.host, u.port, u.username, u.password, u.tls) == ("127.0.0.1", 18883, None, None, False)
    assert parse_mqtt_url("mqtt://broker.local").port == 1883
    assert parse_mqtt_url("mqtts://broker.local").port == 8883 and parse_mqtt_url("mqtts://h").tls
    u = parse_mqtt_url("mqtt://ops:s%40cret@10.0.0.2:1884/")
    assert (u.username, u.password, u.port) == ("ops", "s@cret", 1884)
    assert "s@cret" not in str(u) and str(u) == "mqtt://ops@10.0.0.2:1884"


@pytest.mark.parametrize("bad", ["127.0.0.1:1883", "http://h:1883", "mqtt://", "mqtt://h:notaport",
                                 "mqtt://h:70000", "mqtt://h:0", "mqtt://h:1883/topic", "mqtt://h?x=1"])
def test_bad_urls(bad: str) -> None:
    with pytest.raises(MqttUrlError, match="--mqtt"):
        parse_mqtt_url(bad)


def test_topics() -> None:
    t = Topics("alpha")
    assert t.status == "cotrack/alpha/status"
    assert t.state(3) == "cotrack/alpha/vehicle/3/state"
    assert (t.estimate, t.plan, t.metrics, t.events) == (
        "cotrack/alpha/target/estimate", "cotrack/alpha/plan", "cotrack/alpha/metrics", "cotrack/alpha/events")
    assert (t.cmd, t.cmd_reply) == ("cotrack/alpha/cmd", "cotrack/alpha/cmd/reply")
    for bad in ("", "a/b", "a+", "#", " a"):
        with pytest.raises(ValueError):
            Topics(bad)


def test_encode_is_strict_json() -> None:
    data = encode({"a": np.float64("nan"), "b": np.arange(3), "c": (1.5, float("inf")), "d": np.bool_(True)})
    assert json.loads(data) == {"a": None, "b": [0, 1, 2], "c": [1.5, None], "d": True}
    with pytest.raises(TypeError):
        encode({"x": object()})


def test_state_and_estimate_payloads() -> None:
    u = UavObs(2, 1.234567, -5.0, 200.0, math.pi / 2, -0.1, 30.0, math.radians(45), 0.5)
    p = state_payload(7.0, u, mode="GUIDED")
    assert p["sysid"] == 2 and p["east_m"] == 1.23 and p["yaw_deg"] == 90.0 and p["mode"] == "GUIDED"
    e = estimate_payload(1.0, [1, 2, 3, 4, 0, 0], np.diag([4.0, 1.0, 1, 1, 1, 1]))
    assert e["sigma_max_m"] == 2.0 and e["cov_m2"] == [[4.0, 0.0], [0.0, 1.0]]
    with pytest.raises(TypeError):
        metrics_payload(0.0, {"x": "text"})


def test_commands_valid() -> None:
    assert parse_command(b'{"id": 1, "cmd": "pause"}') == (1, {"cmd": "pause"})
    assert parse_command('{"cmd": "Resume"}') == (None, {"cmd": "resume"})
    assert parse_command('{"id": "a", "cmd": "method", "method": "CMAES"}') == ("a", {"cmd": "method", "method": "cmaes"})
    assert parse_command('{"cmd": "weights", "w2": 0, "w3": 1.5}')[1] == {"cmd": "weights", "w2": 0.0, "w3": 1.5}


@pytest.mark.parametrize("raw, cid, words", [
    (b"\xff\xfe", None, "not valid JSON"),
    ("[]", None, "JSON object"),
    ('{"id": 2}', 2, "missing 'cmd'"),
    ('{"id": 3, "cmd": "land"}', 3, "unknown command"),
    ('{"id": 4, "cmd": "method"}', 4, "one of cro, ga, pso, cmaes, lgvf"),
    ('{"id": 5, "cmd": "weights"}', 5, "at least one"),
    ('{"id": 6, "cmd": "weights", "w1": -1}', 6, "finite number >= 0"),
    ('{"id": 7, "cmd": "weights", "w1": true}', 7, "finite number"),
    ('{"id": 8, "cmd": "pause", "force": 1}', 8, "unexpected field"),
    ('{"id": [1], "cmd": "pause"}', None, "'id' must be"),
    ("x" * 20000, None, "too large"),
])
def test_commands_invalid(raw, cid, words: str) -> None:
    with pytest.raises(CommandError, match=words) as ei:
        parse_command(raw)
    assert ei.value.cmd_id == cid
