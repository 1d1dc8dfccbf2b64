"""cotrack's MQTT topic tree, JSON payloads and command grammar (sans-IO).

The ground station's bridge (``gcs_planner.adapters.mqtt_bridge``) moves these bytes;
everything that decides *what* the bytes are lives here, without sockets, so it can be
tested with plain values.

Topic tree (``<fleet>`` defaults to ``default``; no ``/``, ``+`` or ``#`` in it)::

    cotrack/<fleet>/status                   retained, qos 1: {"status": "online"|"offline", ...}
                                             (the last will is "offline" with "clean": false)
    cotrack/<fleet>/vehicle/<sysid>/state    one UAV's reported state
    cotrack/<fleet>/target/estimate          filtered target state and covariance
    cotrack/<fleet>/plan                     the latest decision (roll commands, horizons; with
                                             the ground station's online identification also
                                             "roll_model": {sysid: {lag_s, delay_s, tau_s,
                                             turn_gain, rms_deg, sep_margin_m, ...}})
    cotrack/<fleet>/metrics                  scalar metrics (cost, decision time, ...)
    cotrack/<fleet>/events                   event lines
    cotrack/<fleet>/cmd                      commands TO the ground station (subscribed, qos 1)
    cotrack/<fleet>/cmd/reply                one reply per command

Every payload is a UTF-8 JSON object; non-finite numbers are sent as ``null``. ``t`` is
sim time in seconds. Angles in degrees, distances in metres (local ENU of the scenario).

Commands (JSON object; ``id`` is optional and echoed back)::

    {"id": 1, "cmd": "pause"}                      stop planning (setpoints hold)
    {"id": 2, "cmd": "resume"}
    {"id": 3, "cmd": "method", "method": "pso"}    cro | ga | pso | cmaes | lgvf
    {"id": 4, "cmd": "weights", "w1": 1.0, "w3": 0.5}   any of w1, w2, w3 (finite, >= 0)
    {"id": 5, "cmd": "cue", "x": 620, "y": 410, "radius_m": 150}
                                                   an operator's cue: the target is within radius_m
                                                   (default 150) of x m east, y m north of the map
                                                   origin; or "lat" / "lon" (degrees) for x / y

A cue outside the map, inside a building or malformed is refused (``ok`` false, ``error`` says
why) and changes nothing; an accepted one's result is the cue in the map's frame.

Reply: ``{"id": <echo or null>, "ok": true|false, "error": null|"why", "result": {...}|null}``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import unquote, urlsplit

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "COMMANDS",
    "METHODS",
    "CommandError",
    "MqttUrl",
    "MqttUrlError",
    "Topics",
    "decision_payload",
    "encode",
    "estimate_payload",
    "event_payload",
    "metrics_payload",
    "parse_command",
    "parse_mqtt_url",
    "reply_payload",
    "state_payload",
    "status_payload",
]

ROOT = "cotrack"
COMMANDS = ("pause", "resume", "method", "weights", "cue")
METHODS = ("cro", "ga", "pso", "cmaes", "lgvf")
WEIGHTS = ("w1", "w2", "w3")
MAX_COMMAND_BYTES = 16 * 1024


class MqttUrlError(ValueError):
    """An ``--mqtt`` URL that cannot be used; the message shows the accepted form."""


class CommandError(ValueError):
    """A command that is malformed or not allowed; the message goes into the reply."""


@dataclass(frozen=True)
class MqttUrl:
    """A parsed ``--mqtt`` URL: ``mqtt[s]://[user[:password]@]host[:port]``."""

    host: str
    port: int
    username: str | None = None
    password: str | None = None
    tls: bool = False

    def __str__(self) -> str:  # never shows the password
        user = f"{self.username}@" if self.username else ""
        return f"{'mqtts' if self.tls else 'mqtt'}://{user}{self.host}:{self.port}"


_URL_FORM = "expected mqtt://[user[:password]@]HOST[:PORT] (or mqtts:// for TLS)"


def parse_mqtt_url(url: str) -> MqttUrl:
    """Parse an ``--mqtt`` URL (default port 1883, 8883 for ``mqtts``).

    Raises:
        MqttUrlError: wrong scheme, no host, bad port, or a path/query.
    """
    text = url.strip()
    if "://" not in text:
        raise MqttUrlError(f"--mqtt {url!r}: {_URL_FORM}")
    parts = urlsplit(text)
    if parts.scheme not in ("mqtt", "mqtts"):
        raise MqttUrlError(f"--mqtt {url!r}: unknown scheme {parts.scheme!r}; {_URL_FORM}")
    if not parts.hostname:
        raise MqttUrlError(f"--mqtt {url!r}: no host; {_URL_FORM}")
    try:
        port = parts.port
    except ValueError:
        raise MqttUrlError(f"--mqtt {url!r}: bad port; {_URL_FORM}") from None
    if port == 0:
        raise MqttUrlError(f"--mqtt {url!r}: port must be 1-65535")
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        raise MqttUrlError(f"--mqtt {url!r}: no path or query allowed; {_URL_FORM}")
    tls = parts.scheme == "mqtts"
    return MqttUrl(
        host=parts.hostname,
        port=port if port is not None else (8883 if tls else 1883),
        username=unquote(parts.username) if parts.username else None,
        password=unquote(parts.password) if parts.password is not None else None,
        tls=tls,
    )


@dataclass(frozen=True)
class Topics:
    """Topic names for one fleet."""

    fleet: str = "default"

    def __post_init__(self) -> None:
        if not self.fleet or any(c in self.fleet for c in "/+#\0") or self.fleet != self.fleet.strip():
            raise ValueError(f"fleet name {self.fleet!r}: must be non-empty, without '/', '+', '#' or spaces around")

    @property
    def base(self) -> str:
        """``cotrack/<fleet>``: the prefix of every topic of the fleet."""
        return f"{ROOT}/{self.fleet}"

    @property
    def status(self) -> str:
        """The retained online/offline status (the bridge's last will)."""
        return f"{self.base}/status"

    def state(self, sysid: int) -> str:
        """The reported state of vehicle ``sysid``."""
        return f"{self.base}/vehicle/{int(sysid)}/state"

    @property
    def estimate(self) -> str:
        """The filtered target state and covariance."""
        return f"{self.base}/target/estimate"

    @property
    def plan(self) -> str:
        """The latest decision (roll commands, horizons)."""
        return f"{self.base}/plan"

    @property
    def metrics(self) -> str:
        """Scalar metrics (cost, decision time, ...)."""
        return f"{self.base}/metrics"

    @property
    def events(self) -> str:
        """Event lines."""
        return f"{self.base}/events"

    @property
    def cmd(self) -> str:
        """Commands to the ground station (the bridge subscribes, qos 1)."""
        return f"{self.base}/cmd"

    @property
    def cmd_reply(self) -> str:
        """One reply per command received on :attr:`cmd`."""
        return f"{self.base}/cmd/reply"


# ----------------------------------------------------------------------------- payloads


def _clean(value: Any) -> Any:
    """JSON-ready copy: numpy -> Python, non-finite floats -> None, tuples -> lists."""
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if value is None or isinstance(value, (str, int, bool)):
        return value
    raise TypeError(f"cannot send {type(value).__name__} as JSON")


def encode(payload: Mapping[str, Any]) -> bytes:
    """Strict JSON bytes (no NaN/Infinity tokens) of a payload dict.

    Raises:
        TypeError: a value that has no JSON form.
    """
    return json.dumps(_clean(payload), allow_nan=False, separators=(",", ":")).encode()


def _r(x: float, nd: int = 3) -> float | None:
    f = float(x)
    return round(f, nd) if math.isfinite(f) else None


def status_payload(fleet: str, online: bool, *, clean: bool = True) -> dict[str, Any]:
    """Retained status; the last will is ``status_payload(fleet, False, clean=False)``."""
    out: dict[str, Any] = {"status": "online" if online else "offline", "fleet": fleet}
    if not online:
        out["clean"] = clean
    return out


def state_payload(t_s: float, uav: Any, **extra: Any) -> dict[str, Any]:
    """A vehicle's state from a ``gcs_planner.contract.UavObs`` (plus e.g. ``mode``, ``link``)."""
    out: dict[str, Any] = {
        "t": _r(t_s), "sysid": int(uav.sysid),
        "east_m": _r(uav.east, 2), "north_m": _r(uav.north, 2), "alt_m": _r(uav.alt_m, 2),
        "yaw_deg": _r(math.degrees(uav.yaw_rad), 2), "roll_deg": _r(math.degrees(uav.roll_rad), 2),
        "airspeed_mps": _r(uav.airspeed_mps, 2), "roll_limit_deg": _r(math.degrees(uav.roll_limit_rad), 2),
        "tan_fov": _r(uav.tan_fov, 4),
        "wind_east_mps": _r(getattr(uav, "wind_east_mps", 0.0), 2),
        "wind_north_mps": _r(getattr(uav, "wind_north_mps", 0.0), 2),
    }
    out.update(extra)
    return out


def estimate_payload(t_s: float, state: Sequence[float] | NDArray[np.float64], cov: Any) -> dict[str, Any]:
    """Target estimate: state [x, y, vx, vy, (ax, ay)], covariance (>= 2x2) of the position."""
    s = np.asarray(state, dtype=np.float64).ravel()
    c = np.asarray(cov, dtype=np.float64)
    c2 = c[:2, :2] if c.ndim == 2 and c.shape[0] >= 2 else np.full((2, 2), np.nan)
    sigma = math.sqrt(max(0.0, float(np.max(np.linalg.eigvalsh(0.5 * (c2 + c2.T)))))) if np.all(np.isfinite(c2)) else None
    out: dict[str, Any] = {
        "t": _r(t_s), "east_m": _r(s[0], 2) if len(s) > 0 else None, "north_m": _r(s[1], 2) if len(s) > 1 else None,
        "ve_mps": _r(s[2], 3) if len(s) > 2 else None, "vn_mps": _r(s[3], 3) if len(s) > 3 else None,
        "cov_m2": [[_r(v, 3) for v in row] for row in c2], "sigma_max_m": _r(sigma, 3) if sigma is not None else None,
    }
    return out


def decision_payload(decision: Any, method: str | None = None) -> dict[str, Any]:
    """The plan of a ``gcs_planner.contract.Decision`` (angles in degrees, paths as [east, north]).

    ``roll_model``: each vehicle's identified roll model (``decision.info["roll_model"]``, keyed
    by system id as a string), when the ground station identifies them.
    """
    info = getattr(decision, "info", None)
    models = info.get("roll_model") if isinstance(info, Mapping) else None
    extra: dict[str, Any] = {"roll_model": dict(models)} if isinstance(models, Mapping) else {}
    return {
        "t": _r(decision.t_s), "method": method, "sysids": [int(s) for s in decision.sysids],
        "roll_cmd_deg": [_r(math.degrees(v), 3) for v in np.asarray(decision.roll_cmd, dtype=np.float64)],
        "plan_deg": np.round(np.degrees(np.asarray(decision.plan, dtype=np.float64)), 3),
        "predicted_paths_m": np.round(np.asarray(decision.predicted_paths, dtype=np.float64), 2),
        "target_pred_m": np.round(np.asarray(decision.target_pred, dtype=np.float64), 2),
        "cost": _r(decision.cost, 6), "nfev": int(decision.nfev), "solve_s": _r(decision.solve_s, 4),
        **extra,
    }


def metrics_payload(t_s: float, scalars: Mapping[str, Any]) -> dict[str, Any]:
    """``{"t": ..., name: value, ...}``; values must be numbers (or bools/None)."""
    out: dict[str, Any] = {"t": _r(t_s)}
    for k, v in scalars.items():
        if k == "t":
            raise ValueError("metric name 't' is reserved for the time")
        if v is not None and not isinstance(v, (bool, int, float, np.integer, np.floating)):
            raise TypeError(f"metric {k!r}: expected a number, got {type(v).__name__}")
        out[k] = v
    return out


def event_payload(t_s: float, text: str, level: str = "INFO") -> dict[str, Any]:
    """``{"t": ..., "level": "INFO"|"WARN"|..., "text": ...}``: one event line at sim time ``t_s``."""
    return {"t": _r(t_s), "level": str(level).upper(), "text": str(text)}


def reply_payload(cmd_id: Any, ok: bool, error: str | None = None, result: Any = None) -> dict[str, Any]:
    """The reply to one command (module docstring); ``cmd_id`` is the command's ``id``, echoed."""
    return {"id": cmd_id, "ok": bool(ok), "error": error, "result": result}


# ----------------------------------------------------------------------------- commands


def _command_id(obj: Mapping[str, Any]) -> Any:
    cid = obj.get("id")
    if cid is None or isinstance(cid, (str, int)) and not isinstance(cid, bool):
        return cid
    return None


def parse_command(raw: bytes | str) -> tuple[Any, dict[str, Any]]:
    """Validate a command message.

    Returns:
        ``(id, command)`` where ``command`` is normalised: ``{"cmd": "pause"}``,
        ``{"cmd": "method", "method": "pso"}``, ``{"cmd": "weights", "w1": 1.0, ...}``,
        ``{"cmd": "cue", "x": 620.0, "y": 410.0[, "radius_m": 150.0]}`` (or ``lat`` / ``lon``).

    Raises:
        CommandError: carrying ``.cmd_id`` (the id if one could be read, else None).
    """
    cid: Any = None

    def fail(msg: str) -> CommandError:
        err = CommandError(msg)
        err.cmd_id = cid  # type: ignore[attr-defined]
        return err

    if len(raw) > MAX_COMMAND_BYTES:
        raise fail(f"command too large ({len(raw)} bytes > {MAX_COMMAND_BYTES})")
    try:
        obj = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise fail(f"not valid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise fail(f"expected a JSON object, got {type(obj).__name__}")
    cid = _command_id(obj)
    if "id" in obj and obj["id"] is not None and cid is None:
        raise fail("'id' must be a string or an integer")
    name = obj.get("cmd")
    if not isinstance(name, str):
        raise fail(f"missing 'cmd' (one of {', '.join(COMMANDS)})")
    name = name.strip().lower()
    allowed = {"id", "cmd"}
    cmd: dict[str, Any] = {"cmd": name}
    if name in ("pause", "resume"):
        pass
    elif name == "method":
        allowed.add("method")
        m = obj.get("method")
        if not isinstance(m, str) or m.strip().lower() not in METHODS:
            raise fail(f"'method' must be one of {', '.join(METHODS)}, got {m!r}")
        cmd["method"] = m.strip().lower()
    elif name == "weights":
        allowed.update(WEIGHTS)
        for w in WEIGHTS:
            if w in obj:
                v = obj[w]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                    raise fail(f"{w!r} must be a finite number >= 0, got {v!r}")
                cmd[w] = float(v)
        if len(cmd) == 1:
            raise fail("'weights' needs at least one of w1, w2, w3")
    elif name == "cue":
        allowed.update(("x", "y", "lat", "lon", "radius_m"))
        pair = ("x", "y") if "x" in obj or "y" in obj else ("lat", "lon")
        if not all(k in obj for k in pair) or (pair == ("x", "y") and ("lat" in obj or "lon" in obj)):
            raise fail("'cue' needs x and y (metres east, north of the map origin) or lat and lon (degrees), not both")
        for k in (*pair, "radius_m"):
            if k in obj:
                v = obj[k]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise fail(f"{k!r} must be a finite number, got {v!r}")
                cmd[k] = float(v)
        if "radius_m" in cmd and not cmd["radius_m"] > 0:
            raise fail(f"'radius_m' must be > 0, got {cmd['radius_m']!r}")
    else:
        raise fail(f"unknown command {name!r} (one of {', '.join(COMMANDS)})")
    extra = sorted(set(obj) - allowed)
    if extra:
        raise fail(f"unexpected field(s) for {name!r}: {', '.join(extra)}")
    return cid, cmd
