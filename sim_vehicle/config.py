"""The configuration of one ``sim-vehicle`` run: a frozen, validated dataclass.

Built from the command line by ``sim_vehicle.__main__`` (or directly by tests and tools) and
read by :class:`sim_vehicle.fleet.SimFleet` and the loop in ``sim_vehicle.app``. Every check of
a value that does not depend on the sockets happens here, so a bad option fails before any
port is bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from protocol.endpoints import Endpoint
from sim_vehicle.impairments import LinkOutage, LinkSpec, check_link_specs
from sim_vehicle.scenario import Scenario

__all__ = ["TARGET_STARTS", "SimConfig"]

#: ``--target-start`` choices (:attr:`SimConfig.target_start`).
TARGET_STARTS = ("ready", "engaged")


@dataclass(frozen=True)
class SimConfig:
    """Everything ``sim-vehicle`` needs (built from the CLI in ``sim_vehicle.__main__``).

    Each field is the option of the same name (``docs/simulator.md``).

    Attributes:
        scenario: the loaded scenario (``--scenario``).
        count: vehicles; vehicle i (0-based) is system id i + 1 (``--count``, 1..254).
        base_port: UDP port of system id 1; +10 per vehicle (``--base-port``).
        bind: local address the sockets bind (``--bind``).
        speedup: sim clock / wall clock; with ``lockstep`` a pace cap, 0 for none (``--speedup``).
        seed: world seed (``--seed``).
        outs: (host, port) every vehicle also pushes its stream to (``--out``).
        signing_key: 32-byte MAVLink 2 signing key, None unsigned (``--signing-key``).
        truth_log: CSV truth log path (``--truth-log``).
        duration_s: stop after this much sim time, s; None: run until a signal (``--duration``).
        link_outages: silent windows (``--link-outage``).
        params: start-up parameter values by name (``--param``).
        nav_rate_hz: guidance rate (``--nav-rate-hz``).
        peer_timeout_s: forget a peer after this many wall seconds without a frame; 0 never.
        rerun_sinks: ``--rerun`` sink specs.
        rerun_recording_id: the run's shared Rerun recording id.
        roll_lag_s: hidden first-order roll lag, s (``--roll-lag``).
        truth_duration_s: truth log rows up to this sim time only (``--truth-duration``).
        lockstep: the world advances only as far as the ground station released it
            (``--lockstep``, ``protocol.lockstep``).
        links: ``--link`` specs in command-line order (later ones override earlier for
            their vehicles).
        legacy_camera_report: transitional (``--legacy-camera-report on|off``): each simulated
            autopilot (component 1) also sends its camera's CAMERA_TRACKING_GEO_STATUS, as it
            did before the camera became component 100 (for ground stations that predate the
            camera component; cotrack's reads component 100 only). Off (default): only the
            camera component reports.
        autopilots: ``--autopilot`` addresses, one per UAV: the world runs around these external
            autopilots (``sim_vehicle.bridge``) instead of simulating vehicles; ``count`` is
            their number.
        autopilot_timeout_s: wall seconds to wait for every autopilot's first HEARTBEAT
            (``--autopilot-timeout``).
        target_start: with ``autopilots``: ``"ready"`` (default) the target drives from the
            world's start (the ``ready`` line); ``"engaged"`` it stands at its start until a
            ground station has sent every vehicle its first attitude setpoint
            (``--target-start``, ``sim_vehicle.bridge.fleet``).
    """

    scenario: Scenario
    count: int
    base_port: int = 14560
    bind: str = "127.0.0.1"
    speedup: float = 1.0
    seed: int = 0
    outs: tuple[tuple[str, int], ...] = ()
    signing_key: bytes | None = None
    truth_log: Path | None = None
    duration_s: float | None = None
    link_outages: tuple[LinkOutage, ...] = ()
    params: dict[str, float] = field(default_factory=dict)
    nav_rate_hz: float = 10.0
    peer_timeout_s: float = 0.0
    rerun_sinks: tuple[str, ...] = ()
    rerun_recording_id: str | None = None
    roll_lag_s: float = 0.0
    truth_duration_s: float | None = None
    lockstep: bool = False
    links: tuple[LinkSpec, ...] = ()
    legacy_camera_report: bool = False
    autopilots: tuple[Endpoint, ...] = ()
    autopilot_timeout_s: float = 60.0
    target_start: str = "ready"

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ValueError("--count must be >= 1")
        if not (self.speedup >= 0 and math.isfinite(self.speedup)):
            raise ValueError("--speedup must be a positive number (0, as fast as possible, with --lockstep)")
        if self.speedup == 0 and not self.lockstep:
            raise ValueError("--speedup 0 (as fast as possible) needs --lockstep: a free-running "
                             "clock needs a pace")
        if not 1 <= self.base_port <= 65535 - 10 * (self.count - 1):
            raise ValueError("--base-port + 10*(count-1) must be a valid UDP port")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError("--duration must be > 0")
        if not (self.nav_rate_hz > 0 and math.isfinite(self.nav_rate_hz)):
            raise ValueError("--nav-rate-hz must be a positive number")
        if not self.peer_timeout_s >= 0:
            raise ValueError("--peer-timeout must be >= 0")
        if not (math.isfinite(self.roll_lag_s) and self.roll_lag_s >= 0):
            raise ValueError(f"--roll-lag must be a finite number of seconds >= 0, got {self.roll_lag_s!r}")
        if self.truth_duration_s is not None and not (
                math.isfinite(self.truth_duration_s) and self.truth_duration_s > 0):
            raise ValueError(f"--truth-duration must be a positive number of seconds, got {self.truth_duration_s!r}")
        if self.count > 254:
            raise ValueError("--count must be <= 254 (system ids 1..254)")
        check_link_specs(self.links, self.count)
        if self.target_start not in TARGET_STARTS:
            raise ValueError(f"--target-start must be one of {', '.join(TARGET_STARTS)}, got {self.target_start!r}")
        if self.target_start != "ready" and not self.autopilots:
            raise ValueError("--target-start engaged needs --autopilot: cotrack's own vehicles are handed over "
                             "at the world's start")
        if self.autopilots:
            self._check_bridge()

    def _check_bridge(self) -> None:
        """Options that only a simulated vehicle has make no sense around external autopilots."""
        if self.count != len(self.autopilots):
            raise ValueError(f"--count {self.count} but {len(self.autopilots)} --autopilot addresses: "
                             "one UAV per autopilot")
        unsupported = [flag for flag, used in (
            ("--lockstep", self.lockstep), ("--roll-lag", self.roll_lag_s != 0), ("--param", bool(self.params)),
            ("--link", bool(self.links)), ("--link-outage", bool(self.link_outages))) if used]
        if unsupported:
            raise ValueError(f"{', '.join(unsupported)} cannot be used with --autopilot: the autopilots "
                             "fly themselves (their own parameters, their own clock)")
        if not (math.isfinite(self.autopilot_timeout_s) and self.autopilot_timeout_s > 0):
            raise ValueError(f"--autopilot-timeout must be > 0, got {self.autopilot_timeout_s!r}")
