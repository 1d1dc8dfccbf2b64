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

from sim_vehicle.impairments import LinkOutage, LinkSpec, check_link_specs
from sim_vehicle.scenario import Scenario

__all__ = ["SimConfig"]


@dataclass(frozen=True)
class SimConfig:
    """Everything ``sim-vehicle`` needs (built from the CLI in ``sim_vehicle.__main__``)."""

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
    #: the world advances only as far as the ground station released it (``protocol.lockstep``)
    lockstep: bool = False
    #: ``--link`` specs in command-line order (later ones override earlier for their vehicles)
    links: tuple[LinkSpec, ...] = ()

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
