"""The true closest approach of the vehicles between their reports (pure).

The summary's minimum separation is not the distance at the reports' instants (two vehicles
crossing between two reports, or between two decisions, come closer than any sample shows):
each vehicle's reported track (GLOBAL_POSITION_INT, ENU m, sim time) is taken as straight
between consecutive reports, and for every pair, on every interval where both tracks are
known, the closest approach of the two linearly moving points is found analytically (the
minimum of a quadratic in time). Each interval is evaluated once: when the later of the two
segments that cover it arrives.

Reports further apart than ``max_gap_s`` (lost frames, an outage) are not bridged: the motion
between them is unknown, so the segment is skipped and counted (:attr:`Separation.gaps`). A
vehicle whose clock goes back (a restarted autopilot) starts a new track. Vehicles on
different clocks (different simulators) are compared only where their times overlap, as before.
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["Separation", "closest_approach"]

#: (t s, east m, north m, up m)
Sample = tuple[float, float, float, float]


def closest_approach(t0: float, t1: float, a0: tuple[float, float, float], a1: tuple[float, float, float],
                     b0: tuple[float, float, float], b1: tuple[float, float, float]) -> tuple[float, float]:
    """(distance m, time s) of the closest approach of two points moving linearly over [t0, t1].

    ``a0``/``a1`` and ``b0``/``b1``: the two points' positions at t0 and t1 (3D, m).
    """
    d0 = [a0[i] - b0[i] for i in range(3)]
    dv = [(a1[i] - b1[i]) - d0[i] for i in range(3)]
    vv = sum(x * x for x in dv)
    s = 0.0 if vv <= 1e-12 else min(1.0, max(0.0, -sum(d0[i] * dv[i] for i in range(3)) / vv))
    return math.sqrt(sum((d0[i] + s * dv[i]) ** 2 for i in range(3))), t0 + s * (t1 - t0)


def _at(seg: tuple[Sample, Sample], t: float) -> tuple[float, float, float]:
    (ta, *pa), (tb, *pb) = seg
    f = 0.0 if tb <= ta else (t - ta) / (tb - ta)
    return pa[0] + f * (pb[0] - pa[0]), pa[1] + f * (pb[1] - pa[1]), pa[2] + f * (pb[2] - pa[2])


class Separation:
    """Running minimum of the pairwise true closest approach (see the module doc).

    Args:
        max_gap_s: reports of one vehicle further apart than this (sim s) are not interpolated.
        history: reports kept per vehicle (they must cover the other vehicles' report lag).
    """

    def __init__(self, max_gap_s: float = 1.0, history: int = 64) -> None:
        self.max_gap_s = max_gap_s
        self._tracks: dict[int, deque[Sample]] = {}
        self._history = history
        self.min_m = math.inf
        #: (sim time, lower sysid, higher sysid) of the minimum, None before a pair was compared
        self.min_at: tuple[float, int, int] | None = None
        self.gaps = 0  # segments not interpolated (reports too far apart)
        self.pairs_checked = 0  # (pair, interval) evaluations

    def add(self, sysid: int, t_s: float, east: float, north: float, up: float) -> None:
        """A reported position of ``sysid`` at sim time ``t_s``."""
        if not all(math.isfinite(v) for v in (t_s, east, north, up)):
            return
        tr = self._tracks.setdefault(sysid, deque(maxlen=self._history))
        if tr and t_s < tr[-1][0] - 1.0:
            tr.clear()  # a clock that went back: a restarted vehicle, a new track
        if tr and t_s <= tr[-1][0]:
            return  # reordered or repeated: not a new segment
        tr.append((t_s, east, north, up))
        if len(tr) < 2:
            return
        seg = (tr[-2], tr[-1])
        if seg[1][0] - seg[0][0] > self.max_gap_s:
            self.gaps += 1
            return
        for other, otr in self._tracks.items():
            if other != sysid:
                self._pair(sysid, seg, other, otr)

    def _pair(self, sysid: int, seg: tuple[Sample, Sample], other: int, otr: deque[Sample]) -> None:
        t0, t1 = seg[0][0], seg[1][0]
        for j in range(len(otr) - 1):
            oseg = (otr[j], otr[j + 1])
            lo, hi = max(t0, oseg[0][0]), min(t1, oseg[1][0])
            if hi < lo or oseg[1][0] - oseg[0][0] > self.max_gap_s:
                continue
            d, t = closest_approach(lo, hi, _at(seg, lo), _at(seg, hi), _at(oseg, lo), _at(oseg, hi))
            self.pairs_checked += 1
            if d < self.min_m:
                self.min_m = d
                self.min_at = (t, min(sysid, other), max(sysid, other))
