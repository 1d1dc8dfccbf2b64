"""Line-of-sight kernels (numba): the slab test of a segment against buildings, by azimuth sector.

Mirrors ``uavworld.visibility.line_of_sight_clear`` (closed boxes, same epsilon), which numba
cannot compile; ``tests/unit/gcs_planner/planning/test_cost.py`` checks them against it. Used by
the horizon cost (:mod:`gcs_planner.planning.cost_kernel`) and the search's view table
(:mod:`gcs_planner.planning.search.belief`).

numba's cache keys a compiled function on its own file's source only, so a kernel compiled into
another file's cached function (the cost's cfunc, the view table) would be served stale after an
edit here. Every module that compiles these in therefore carries this file's SHA-256
(:data:`gcs_planner.planning.cost_kernel.LOS_KERNEL_SHA256`, and a comment in ``belief.py``):
editing this file fails ``tests/unit/gcs_planner/planning/test_cost_cache.py`` until the hashes
are updated, which changes those files and so their cache keys.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["AZIMUTH_ALL_M", "AZIMUTH_PAD_M", "AZIMUTH_SECTORS", "azimuth_bins_kernel", "box_blocks_kernel",
           "los_clear_binned_kernel", "los_clear_kernel"]

_EPS = 1e-9


@njit(cache=True)
def box_blocks_kernel(sx: float, sy: float, sz: float, tx: float, ty: float, tz: float,
                      boxes: np.ndarray, b: int, k: float) -> bool:
    """Slab test of the segment S->T against row ``b`` of ``boxes`` (B, 5): True if it hits the box.

    A box outside the segment's bounding box is skipped before the slab arithmetic (it cannot
    be hit, and the slab test says so too: the result is the same, the test cheaper). With
    ``k >= 0`` (the segment's horizontal length over its height above T, ``d / (sz - tz)``, S
    above T) a box is also skipped when its footprint is farther than ``(height - tz) k + 1 m``
    from T: the segment is above the box's height everywhere over that footprint (at horizontal
    distance s from T the segment is at ``tz + s / k``), so it cannot be hit either.
    """
    lo0 = boxes[b, 0]
    lo1 = boxes[b, 1]
    hi0 = boxes[b, 2]
    hi1 = boxes[b, 3]
    hi2 = boxes[b, 4]
    if k >= 0.0:
        ex = max(0.0, max(lo0 - tx, tx - hi0))
        ey = max(0.0, max(lo1 - ty, ty - hi1))
        r = max(hi2 - tz, 0.0) * k + 1.0
        if ex * ex + ey * ey > r * r:
            return False  # the segment passes above this box
    # the segment's bounding box misses the closed box: no hit (the slab test's answer too)
    if max(sx, tx) < lo0 or min(sx, tx) > hi0 or max(sy, ty) < lo1 or min(sy, ty) > hi1:
        return False
    dx = tx - sx
    dy = ty - sy
    dz = tz - sz
    t_lo = -math.inf
    t_hi = math.inf
    # axis x
    if abs(dx) < _EPS:
        if sx < lo0 or sx > hi0:
            return False
    else:
        t1 = (lo0 - sx) / dx
        t2 = (hi0 - sx) / dx
        t_lo = max(t_lo, min(t1, t2))
        t_hi = min(t_hi, max(t1, t2))
    if abs(dy) < _EPS:
        if sy < lo1 or sy > hi1:
            return False
    else:
        t1 = (lo1 - sy) / dy
        t2 = (hi1 - sy) / dy
        t_lo = max(t_lo, min(t1, t2))
        t_hi = min(t_hi, max(t1, t2))
    if abs(dz) < _EPS:
        if sz < 0.0 or sz > hi2:
            return False
    else:
        t1 = (0.0 - sz) / dz
        t2 = (hi2 - sz) / dz
        t_lo = max(t_lo, min(t1, t2))
        t_hi = min(t_hi, max(t1, t2))
    t_lo = max(t_lo, 0.0)
    t_hi = min(t_hi, 1.0)
    return t_lo <= t_hi and t_lo < 1.0 - _EPS


@njit(cache=True)
def los_clear_kernel(sx: float, sy: float, sz: float, tx: float, ty: float, tz: float,
                     boxes: np.ndarray, nbox: int, k: float = -1.0) -> bool:
    """Slab test of the segment S->T against the first ``nbox`` rows of ``boxes`` (B, 5): True if clear.

    Each box by :func:`box_blocks_kernel` (``k`` as there); stops at the first that blocks.
    """
    for b in range(nbox):
        if box_blocks_kernel(sx, sy, sz, tx, ty, tz, boxes, b, k):
            return False
    return True


@njit(cache=True)
def los_clear_binned_kernel(sx: float, sy: float, sz: float, tx: float, ty: float, tz: float,
                            boxes: np.ndarray, row: np.ndarray, k: float = -1.0) -> bool:
    """:func:`los_clear_kernel` over only the boxes of the azimuth sector of S seen from T.

    ``row`` is one row of :func:`azimuth_bins_kernel`'s table: ``[NB, off_0 .. off_NB, i ...]``;
    the boxes of sector ``s`` (the bearing of S from T in ``[-pi + 2 pi s / NB, -pi + 2 pi (s + 1)
    / NB)``) are ``boxes[row[p]]`` for ``p`` in ``row[1 + s] .. row[2 + s] - 1``. The answer is
    that of :func:`los_clear_kernel` over every box: a box that can block the segment lies
    across its bearing, and every such box is in that sector's list (see
    :func:`azimuth_bins_kernel`).
    """
    nb = row[0]
    beta = math.atan2(sy - ty, sx - tx)
    s = int((beta + math.pi) * nb / (2.0 * math.pi))
    s = min(max(s, 0), nb - 1)
    for p in range(row[1 + s], row[2 + s]):
        if box_blocks_kernel(sx, sy, sz, tx, ty, tz, boxes, row[p], k):
            return False
    return True


#: Azimuth sectors of the line-of-sight box lists (:func:`azimuth_bins_kernel`).
AZIMUTH_SECTORS = 32
#: A box whose footprint (widened by :data:`AZIMUTH_PAD_M`) comes within this of the target is
#: listed in every sector (a short or vertical segment has no reliable bearing), m.
AZIMUTH_ALL_M = 2.0
#: Each footprint is widened by this before its bearings are taken (a margin against rounding
#: in the bearing: 1 m is 1.7 mrad at 600 m, atan2's error is 1e-16), m.
AZIMUTH_PAD_M = 1.0


@njit(cache=True)
def azimuth_bins_kernel(boxes: np.ndarray, nbox: np.ndarray, tgt: np.ndarray, nb: int) -> np.ndarray:
    """Per virtual step, the boxes that lie across each of ``nb`` azimuth sectors about its target.

    Row ``j`` of the (L, W) int64 table is ``[nb, off_0 .. off_nb, i ...]``: sector ``s`` lists
    the rows ``i`` of ``boxes[j]`` whose footprint, widened by :data:`AZIMUTH_PAD_M`, spans a
    bearing (from ``tgt[j]``) in the sector (boxes within :data:`AZIMUTH_ALL_M` of the target:
    every sector), in the order of ``boxes[j]``; the rest of the row is padding. A segment from S
    down to the target can only hit a box whose footprint its ground track crosses, and that
    track lies on one bearing from the target, so :func:`los_clear_binned_kernel` gives the
    answer of the full list. [ours] A footprint seen from outside spans less than pi, so its
    bearings are the four corners' about the bearing of its centre.
    """
    L = boxes.shape[0]
    sec_lo = np.zeros((L, boxes.shape[1]), dtype=np.int64)
    sec_n = np.zeros((L, boxes.shape[1]), dtype=np.int64)
    width = 0
    two_pi = 2.0 * math.pi
    for j in range(L):
        tx = tgt[j, 0]
        ty = tgt[j, 1]
        total = 0
        for b in range(nbox[j]):
            lo0 = boxes[j, b, 0] - AZIMUTH_PAD_M
            lo1 = boxes[j, b, 1] - AZIMUTH_PAD_M
            hi0 = boxes[j, b, 2] + AZIMUTH_PAD_M
            hi1 = boxes[j, b, 3] + AZIMUTH_PAD_M
            ex = max(0.0, max(lo0 - tx, tx - hi0))
            ey = max(0.0, max(lo1 - ty, ty - hi1))
            if ex * ex + ey * ey <= AZIMUTH_ALL_M * AZIMUTH_ALL_M:
                sec_lo[j, b] = 0
                sec_n[j, b] = nb
            else:
                c = math.atan2(0.5 * (lo1 + hi1) - ty, 0.5 * (lo0 + hi0) - tx)
                dmin = 0.0
                dmax = 0.0
                for q in range(4):
                    cx = lo0 if q < 2 else hi0
                    cy = lo1 if q % 2 == 0 else hi1
                    d = math.atan2(cy - ty, cx - tx) - c
                    if d > math.pi:
                        d -= two_pi
                    elif d < -math.pi:
                        d += two_pi
                    dmin = min(dmin, d)
                    dmax = max(dmax, d)
                s0 = int(math.floor((c + dmin + math.pi) * nb / two_pi))
                s1 = int(math.floor((c + dmax + math.pi) * nb / two_pi))
                sec_lo[j, b] = s0
                sec_n[j, b] = min(nb, s1 - s0 + 1)
            total += sec_n[j, b]
        width = max(width, 2 + nb + total)
    out = np.zeros((L, width), dtype=np.int64)
    for j in range(L):
        out[j, 0] = nb
        p = 2 + nb
        for s in range(nb):
            out[j, 1 + s] = p
            for b in range(nbox[j]):
                d = (s - sec_lo[j, b]) % nb
                if d < sec_n[j, b]:
                    out[j, p] = b
                    p += 1
        out[j, 1 + nb] = p
    return out
