"""The true closest approach of every UAV pair, at the physics rate, and its summary file.

Pure (no clock, no I/O but :func:`write_summary`). :class:`SeparationMonitor` is fed the true
positions after every physics tick (the simulator's own planes, or the autopilots' truth in
``sim-vehicle --autopilot``). Between two ticks each UAV moves on a straight segment, so a
pair's closest approach in that interval is the minimum of the distance between two points
moving linearly (a quadratic in the fraction of the tick), not only the distance at the
ticks: two planes crossing at 60 m/s closing speed come 1.2 m closer between 50 Hz ticks
than either tick shows. Distances are 3D (east, north, height), in metres.

A UAV whose position is not known (NaN: an autopilot not heard yet) takes no part; a pair is
measured from the first tick both are known. The summary (``<truth log>.summary.json``)
carries the fleet minimum, when and between whom it happened, and every pair's minimum, over
the truth log's window (``--truth-duration``), so campaigns read the true separation from
the simulator instead of the ground station's sampled one.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from uavworld.arrays import F64

__all__ = ["SeparationMonitor", "summary_path", "write_summary"]


def summary_path(truth_log: Path) -> Path:
    """``<truth log>.summary.json`` next to the truth log (e.g. ``truth.csv.summary.json``)."""
    return truth_log.with_name(truth_log.name + ".summary.json")


class SeparationMonitor:
    """Per-pair minimum distance over linear motion between ticks (module docstring).

    Args:
        sysids: the UAVs' system ids, in the order of the position rows.
    """

    def __init__(self, sysids: list[int]) -> None:
        self.sysids = list(sysids)
        n = len(self.sysids)
        self._i, self._j = np.triu_indices(n, k=1)
        self.min_m = np.full(len(self._i), math.inf)
        self.min_t_s = np.full(len(self._i), math.nan)
        self._prev: F64 | None = None
        self._prev_t = 0.0
        self.ticks = 0

    def update(self, t_s: float, positions: F64) -> None:
        """Account the interval from the previous call to ``t_s`` with ``positions`` (N, 3) now."""
        pos = np.asarray(positions, dtype=np.float64)
        rel1 = pos[self._j] - pos[self._i]
        if self._prev is None or len(self._i) == 0:
            rel0, t0 = rel1, t_s
        else:
            rel0, t0 = self._prev[self._j] - self._prev[self._i], self._prev_t
            unknown0 = np.asarray(~np.isfinite(rel0).all(axis=1), dtype=np.bool_)
            rel0 = np.where(unknown0[:, None], rel1, rel0)  # a pair known only now starts here
        d = rel1 - rel0
        dd = np.einsum("ij,ij->i", d, d)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(dd > 0, np.clip(-np.einsum("ij,ij->i", rel0, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0), 0.0)
        closest = rel0 + s[:, None] * d
        dist = np.sqrt(np.einsum("ij,ij->i", closest, closest))
        better = np.isfinite(dist) & (dist < self.min_m)
        self.min_m[better] = dist[better]
        self.min_t_s[better] = (t0 + s * (t_s - t0))[better]
        self._prev, self._prev_t = pos.copy(), t_s
        self.ticks += 1

    @property
    def minimum_m(self) -> float:
        """The fleet's smallest true separation so far, m (NaN with fewer than two known UAVs)."""
        finite = self.min_m[np.isfinite(self.min_m)]
        return float(finite.min()) if finite.size else math.nan

    def summary(self) -> dict[str, Any]:
        """The JSON-ready summary: fleet minimum, its time and pair, and every pair's minimum."""
        pairs: list[dict[str, Any]] = []
        for k in range(len(self._i)):
            a, b = self.sysids[int(self._i[k])], self.sysids[int(self._j[k])]
            m = float(self.min_m[k])
            pairs.append({"sysids": [a, b], "min_separation_m": round(m, 3) if math.isfinite(m) else None,
                          "t_s": round(float(self.min_t_s[k]), 3) if math.isfinite(m) else None})
        best = min((p for p in pairs if p["min_separation_m"] is not None),
                   key=lambda p: p["min_separation_m"], default=None)
        return {"min_separation_m": None if best is None else best["min_separation_m"],
                "min_separation_t_s": None if best is None else best["t_s"],
                "min_separation_sysids": None if best is None else best["sysids"],
                "pairs": pairs}


def write_summary(path: Path, monitor: SeparationMonitor, extra: dict[str, Any]) -> None:
    """Write ``monitor``'s summary plus ``extra`` (run facts) as JSON to ``path``."""
    data = {**extra, **monitor.summary(), "separation": "3D true closest approach at the physics rate, "
                                                      "linear motion between ticks"}
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
