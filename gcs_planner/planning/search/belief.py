"""Where the target may be while nobody sees it: a probability grid over the map's free ground.

[ours] The paper's planner needs a target estimate. Before the first camera fix, and after the
estimate has gone stale (no fix for ``SearchConfig.lost_after_s``), the ground station searches.
It knows the map, its own settings and what its UAVs saw, so its search runs on a discrete
Bayesian belief (the grid search of Bourgault, Furukawa & Durrant-Whyte, "Optimal search for a
lost target in a Bayesian world", FSR 2003, with the map's buildings as the support):

- **support**: cells of ``cell_m`` whose centre lies on the ground outside every building grown
  by ``street_margin_m`` (the target drives on free ground), restricted to the largest
  4-connected component (the streets a ground vehicle can reach). On a map whose streets are
  narrower than that test resolves (the largest component holds less than
  :data:`CONNECTED_SHARE` of the free cells, or more than :data:`MISSED_SHARE` of them lie on
  streets that only the finer samples below find), a cell is free when its centre or one of a
  lattice of samples every :data:`SUBSAMPLE_M` or less in it is, and stands at the free sample
  nearest its centre: every street at least ``2 street_margin_m + 5`` m wide is then support,
  on the same grid (the same memory and time); maps whose centre grid is connected (every
  built-in map) keep it exactly;
- **prior**: before the first fix, uniform over the support (the search's default "uniform":
  no cue, the target is somewhere on the drivable ground) or, as an operator's setting, a
  Gaussian of std ``prior_std_m`` about a datum ("fleet": the fleet's centroid when the search
  starts, i.e. the fleet was sent to where the target was reported; see
  :class:`gcs_planner.planning.search.searcher.SearchConfig`); after a loss, the estimator's Gaussian
  (its mean and covariance at the switch, the std floored at two cells); each mixed with
  ``floor`` of the uniform one, so that a wrong datum is never believed forever; all restricted
  to the support;
- **motion** (per elapsed time dt): every cell spreads its mass evenly over the support cells
  within ``spread x speed x dt`` of it (a disc kernel, mass-conserving), ``speed`` = the
  estimator's nominal target speed, a ground-station setting. A random walk spreads as the
  square root of time where a vehicle that holds its course spreads linearly: ``spread`` (2 by
  default) makes the walk's reach match a straight mover's over the first few seconds, the
  time scale on which the fleet can act on it (an approximation, not a motion model). A walk
  refills searched ground from its edge as the square root of time, a vehicle that holds its
  course crosses it at its speed: with ``refill_s`` > 0 each step also mixes in a share
  ``1 - exp(-dt / refill_s)`` of the uniform belief (the ground station's setting
  ``SearchConfig.refill_s``), so ground searched a while ago is worth searching again;
- **negative information**: every support cell that a UAV's camera has in view now (inside its
  footprint and with a clear line of sight, :func:`uavworld.visibility.visible`; a pointable
  gimbal's cone about its aim, the richest cell in its reach that it can see,
  :meth:`TargetBelief.in_view`) is multiplied
  by ``p_miss``, the chance that the target there is not reported within one sample time; then
  the grid is renormalised. A camera fix ends the search (the estimator takes over).

Everything here is pure numpy/scipy on the map and the UAV states: no clock, no I/O.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy import ndimage

from gcs_planner.planning.cost_kernel import los_clear_kernel
from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.search.fft_convolve import fftconvolve
from uavworld.arrays import F64
from uavworld.camera import NADIR_PITCH, clamp_tilt, pointable_reach_m, pointing_to, visible_pointed
from uavworld.map import CityMap
from uavworld.visibility import TARGET_HEIGHT_M, line_of_sight_clear, visible

__all__ = ["AIM_CANDIDATES", "TargetBelief", "ViewTable", "cell_centres", "disc_kernel", "map_reach_m"]

#: A pointable camera's search aim is the first it can see (line of sight clear) of this many
#: richest cells in its reach, the nearest first among equally rich ones; none clear: no aim
#: (the gimbal's neutral, and no view).
AIM_CANDIDATES = 64


def cell_centres(lo: float, length: float, n: int) -> F64:
    """(n,) centres of ``n`` equal cells covering ``[lo, lo + length]``."""
    return np.asarray(lo + (np.arange(n) + 0.5) * (length / n), dtype=np.float64)


def disc_kernel(radius_cells: float) -> F64:
    """(2k+1, 2k+1) 0/1 disc of ``radius_cells`` (at least the 3 x 3 cross plus centre)."""
    k = max(1, int(math.ceil(radius_cells)))
    i, j = np.mgrid[-k : k + 1, -k : k + 1]
    disc: F64 = ((i * i + j * j) <= max(radius_cells, 1.0) ** 2 + 1e-9).astype(np.float64)
    return disc


@njit(cache=True)
def _view_table_kernel(gx: np.ndarray, gy: np.ndarray, cx: np.ndarray, cy: np.ndarray, alt: float, reach: float,
                       tz: float, boxes: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    r2 = reach * reach
    nb = boxes.shape[0]
    for g in range(gx.shape[0]):
        for m in range(cx.shape[0]):
            dx = cx[m] - gx[g]
            dy = cy[m] - gy[g]
            if dx * dx + dy * dy <= r2:
                out[g, m] = los_clear_kernel(gx[g], gy[g], alt, cx[m], cy[m], tz, boxes, nb)


#: Least share of the free cells in the largest component for the centre test to be kept.
CONNECTED_SHARE = 0.9
#: Share of sub-sampled cells away from the centre grid above which the map is sub-sampled.
MISSED_SHARE = 0.03
#: Spacing of the sub-samples of a cell on a map whose streets split the centre grid, m.
SUBSAMPLE_M = 5.0


def _centre_support(buildings: F64, X: F64, Y: F64, margin: float) -> tuple[NDArray[np.bool_], NDArray[np.int32], int]:
    """(free, 4-connected labels, count): cells whose centre is outside every box grown by ``margin``."""
    free = np.ones(X.shape, dtype=bool)
    for x0, y0, x1, y1, _h in buildings:
        free &= ~((X >= x0 - margin) & (X <= x1 + margin) & (Y >= y0 - margin) & (Y <= y1 + margin))
    labels, n = ndimage.label(free)  # 4-connectivity
    return free, labels, int(n)


def _split(labels: NDArray[np.int32], n: int) -> bool:
    """True when the largest component holds less than :data:`CONNECTED_SHARE` of the free cells."""
    if n == 0:
        return True
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    return bool(sizes.max() < CONNECTED_SHARE * sizes.sum())


def _streets_missed(centre: NDArray[np.bool_], sub: NDArray[np.bool_]) -> bool:
    """True when the centre test misses whole streets.

    That is, when more than :data:`MISSED_SHARE` of the free cells are free only when
    sub-sampled and have no centre-free cell among their 8 neighbours (the cells the
    sub-samples add at the edge of a wide street all touch a centre-free one).
    """
    near = ndimage.binary_dilation(centre, structure=np.ones((3, 3), dtype=bool))
    return bool((sub & ~near).sum() > MISSED_SHARE * max(int(centre.sum()), 1))


def _subsampled_support(buildings: F64, X: F64, Y: F64, cell_m: float, margin: float) -> tuple[F64, F64, NDArray[np.bool_]]:
    """(X, Y, free) of the sub-sampled cells: free if the centre or a sub-sample is free ground.

    Each cell is sampled on a k x k lattice (spacing ``cell_m / k`` <= :data:`SUBSAMPLE_M`,
    offsets ``(i + 1/2) cell_m / k`` from its corner) as well as at its centre. A cell is free
    when one of those points is outside every box grown by ``margin``; its point (``X``, ``Y``,
    what the cameras and the view table test) is the centre when that is free, else the free
    sample nearest to it. A street whose free band (its width less twice the margin) is at
    least :data:`SUBSAMPLE_M` wide holds a sample in every cross section, so its cells are
    4-connected.
    """
    k = max(1, int(math.ceil(cell_m / SUBSAMPLE_M - 1e-9)))
    offs = (np.arange(k) + 0.5) * (cell_m / k) - 0.5 * cell_m
    dx, dy = (a.ravel() for a in np.meshgrid(offs, offs, indexing="ij"))
    dx = np.r_[0.0, dx]
    dy = np.r_[0.0, dy]  # the centre first: it wins whenever free
    PX = X[..., None] + dx
    PY = Y[..., None] + dy
    ok = np.ones(PX.shape, dtype=bool)
    for x0, y0, x1, y1, _h in buildings:
        ok &= ~((PX >= x0 - margin) & (PX <= x1 + margin) & (PY >= y0 - margin) & (PY <= y1 + margin))
    free: NDArray[np.bool_] = np.asarray(ok.any(axis=-1), dtype=bool)
    d2 = np.where(ok, dx * dx + dy * dy, np.inf)
    pick = np.argmin(d2, axis=-1)[..., None]
    sx: F64 = np.take_along_axis(PX, pick, axis=-1)[..., 0]
    sy: F64 = np.take_along_axis(PY, pick, axis=-1)[..., 0]
    return sx, sy, free


class ViewTable:
    """Precomputed visibility: which support cells a camera above each goal point sees.

    [ours] The goal score of the search needs the mass a UAV would see from a point, and in a
    city of towers that is far less than the mass inside its footprint disc. The map does not
    change, so the table is computed once per map (numba, the cost's own slab test): goal points
    on a ``goal_step_m`` grid over the whole area (a UAV may loiter above buildings), and for
    each the support cells inside the footprint radius ``altitude x tan(theta)`` with a clear
    line of sight from the camera at the map's altitude. ``seen`` is a dense (G, M) boolean
    table (a few MB for a 1.5 km map).

    [ours] With a pointable gimbal (``[sensor] gimbal = "pointable"``) the radius is the
    pointed gimbal's reach at the map's altitude (:func:`uavworld.camera.pointable_reach_m`,
    about 565 m with the defaults): the cells a camera above the goal can see by pointing at
    them, one cone at a time, as the search's aim sweeps them (:meth:`TargetBelief.aims`).
    """

    def __init__(self, belief: TargetBelief, city: CityMap, goal_step_m: float) -> None:
        a = city.area
        n_x = max(1, int(round(a.width_m / goal_step_m)))
        n_y = max(1, int(round(a.height_m / goal_step_m)))
        GX, GY = np.meshgrid(cell_centres(a.x_min, a.width_m, n_x), cell_centres(a.y_min, a.height_m, n_y),
                             indexing="ij")
        self.goals_xy = np.column_stack([GX.ravel(), GY.ravel()])
        self.seen = np.zeros((len(self.goals_xy), belief.cells_xy.shape[0]), dtype=np.bool_)
        boxes = np.ascontiguousarray(belief.buildings, dtype=np.float64).reshape(-1, 5)
        _view_table_kernel(np.ascontiguousarray(self.goals_xy[:, 0]), np.ascontiguousarray(self.goals_xy[:, 1]),
                           np.ascontiguousarray(belief.cells_xy[:, 0]), np.ascontiguousarray(belief.cells_xy[:, 1]),
                           float(city.vehicle.altitude_m), map_reach_m(city), TARGET_HEIGHT_M,
                           boxes, self.seen)
        self._seen_f = self.seen.astype(np.float64)

    def mass(self, p_support: F64) -> F64:
        """(G,) the mass (of the support vector ``p_support``) a camera above each goal sees."""
        out: F64 = self._seen_f @ p_support
        return out


def map_reach_m(city: CityMap) -> float:
    """The camera's planning footprint at the map's altitude: the nadir footprint or the pointed gimbal's reach, m."""
    s = city.sensor
    if not s.pointable:
        return float(city.footprint_radius_m)
    return float(pointable_reach_m(city.vehicle.altitude_m - TARGET_HEIGHT_M, s.half_angle_rad, s.max_tilt_rad,
                                   s.max_range_m))


class TargetBelief:
    """Probability of the target per free cell (see the module docstring).

    Args:
        city: the map.
        cell_m: grid cell size, metres.
        street_margin_m: clearance from walls of the cells counted as free ground.
        speed_mps: spreading speed of the motion model (the nominal target speed).
        p_miss: chance of no report from a cell in view during one sample time.
        spread: reach of the motion model as a multiple of ``speed_mps x dt``.
        floor: share of the uniform prior mixed into every other prior.
        refill_s: time constant (s) of the refill of searched ground (module docstring; 0: none).
    """

    def __init__(self, city: CityMap, *, cell_m: float, street_margin_m: float, speed_mps: float,
                 p_miss: float, spread: float = 2.0, floor: float = 0.2, refill_s: float = 0.0) -> None:
        if not (cell_m > 0 and speed_mps > 0 and 0.0 <= p_miss < 1.0 and street_margin_m >= 0
                and spread > 0 and 0.0 <= floor <= 1.0):
            raise ValueError("TargetBelief: cell_m, speed_mps, spread > 0, 0 <= p_miss < 1, "
                             "street_margin_m >= 0, 0 <= floor <= 1")
        a = city.area
        self.cell_m = float(cell_m)
        self.speed_mps = float(speed_mps) * float(spread)
        self.floor = float(floor)
        self.p_miss = float(p_miss)
        if not (math.isfinite(refill_s) and refill_s >= 0):
            raise ValueError("TargetBelief: refill_s must be a finite number >= 0")
        self.refill_s = float(refill_s)
        self.buildings = np.asarray(city.buildings, dtype=np.float64).reshape(-1, 5)
        self.nx = max(2, int(round(a.width_m / cell_m)))
        self.ny = max(2, int(round(a.height_m / cell_m)))
        self.xs = cell_centres(a.x_min, a.width_m, self.nx)
        self.ys = cell_centres(a.y_min, a.height_m, self.ny)
        X, Y = np.meshgrid(self.xs, self.ys, indexing="ij")
        free, labels, n = _centre_support(self.buildings, X, Y, street_margin_m)
        SX, SY, sub = _subsampled_support(self.buildings, X, Y, self.cell_m, street_margin_m)
        #: True when the cells were sub-sampled (a map whose streets the centre test misses).
        self.subsampled = _split(labels, n) or _streets_missed(free, sub)
        if self.subsampled:
            X, Y, free = SX, SY, sub
            labels, n = ndimage.label(free)
        if n == 0:
            raise ValueError(f"{city.source}: the map has no free ground for the target")
        sizes = np.bincount(labels.ravel(), minlength=n + 1)
        sizes[0] = 0
        self.support = labels == int(np.argmax(sizes))
        self.cells_xy = np.column_stack([X[self.support], Y[self.support]])  # (M, 2)
        self._support_f = self.support.astype(np.float64)
        self.p = np.zeros((self.nx, self.ny))
        self._kernel_r: float | None = None
        self._kernel = disc_kernel(1.0)
        self._nfree = self._support_f
        #: (N, 3) where each pointable camera was aimed by the last :meth:`in_view` (NaN: no aim).
        self.last_aims: F64 = np.zeros((0, 3))
        self.reset_uniform()

    # ------------------------------------------------------------------ priors

    def reset_uniform(self) -> None:
        """The no-cue prior: uniform over the support."""
        self.p = self._support_f / self._support_f.sum()

    def reset_gaussian(self, mean_xy: F64, cov_xy: F64) -> None:
        """A Gaussian (std floored at two cells) on the support, mixed with ``floor`` x uniform.

        Falls back to the uniform prior if the Gaussian has no mass on the support (a mean far
        outside the map) or is not finite.
        """
        mu = np.asarray(mean_xy, dtype=np.float64).reshape(2)
        cov = 0.5 * (np.asarray(cov_xy, dtype=np.float64).reshape(2, 2) + np.asarray(cov_xy).reshape(2, 2).T)
        if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(cov))):
            self.reset_uniform()
            return
        cov = cov + np.eye(2) * (2.0 * self.cell_m) ** 2
        d = self.cells_xy - mu
        try:
            md2 = np.einsum("mi,ij,mj->m", d, np.linalg.inv(cov), d)
        except np.linalg.LinAlgError:
            self.reset_uniform()
            return
        w = np.exp(-0.5 * np.minimum(md2, 700.0))
        if not w.sum() > 1e-12:
            self.reset_uniform()
            return
        u = self._support_f / self._support_f.sum()
        self.p = (1.0 - self.floor) * u
        self.p[self.support] = (1.0 - self.floor) * w / w.sum()
        self.p += self.floor * u

    def reset_cue(self, x_m: float, y_m: float, radius_m: float) -> None:
        """An operator's cue: uniform on the support within ``radius_m`` of (``x_m``, ``y_m``), plus ``floor``.

        The operator says "within R of here", so every drivable cell of that disc is as likely
        as any other (no Gaussian shape the operator did not state); ``floor`` x uniform is mixed
        in as for every prior (a wrong cue is not believed forever). When no support cell is
        that close (a cue beside a wide block, or on a patch the streets do not reach), the
        disc grows to the nearest support cell plus one cell.
        """
        d = np.hypot(self.cells_xy[:, 0] - float(x_m), self.cells_xy[:, 1] - float(y_m))
        w = (d <= max(float(radius_m), float(d.min()) + self.cell_m)).astype(np.float64)
        u = self._support_f / self._support_f.sum()
        self.p = self.floor * u
        self.p[self.support] += (1.0 - self.floor) * w / w.sum()

    # ------------------------------------------------------------------ updates

    def predict(self, dt_s: float) -> None:
        """Motion model over ``dt_s``: each cell's mass spread evenly over the support within reach."""
        if not dt_s > 0:
            return
        r = self.speed_mps * dt_s / self.cell_m
        if self._kernel_r is None or abs(r - self._kernel_r) > 1e-9:
            self._kernel_r = r
            self._kernel = disc_kernel(r)
            self._nfree = np.maximum(fftconvolve(self._support_f, self._kernel, mode="same"), 1.0) * self._support_f
        src = np.divide(self.p, self._nfree, out=np.zeros_like(self.p), where=self._nfree > 0.5)
        p = np.maximum(fftconvolve(src, self._kernel, mode="same"), 0.0) * self._support_f
        if self.refill_s > 0:  # a vehicle that holds its course crosses searched ground
            a = -math.expm1(-dt_s / self.refill_s)
            p = (1.0 - a) * p / max(float(p.sum()), 1e-300) + a * self._support_f / self._support_f.sum()
        self._set(p)

    def in_view(self, fleet: FleetState) -> NDArray[np.bool_]:
        """(nx, ny) support cells some camera of ``fleet`` has in view now (cone and line of sight).

        A nadir camera sees its footprint disc (:func:`uavworld.visibility.visible`). A
        pointable one sees the cone about its aim (:meth:`aims`, the richest cell it can see;
        kept in :attr:`last_aims` for the gimbal commands): in the cone, in range and with a
        clear line of sight (:func:`uavworld.camera.visible_pointed`). The aims are chosen
        camera by camera (sysid order), each from the cells no earlier camera has in view.
        """
        seen = np.zeros(self.cells_xy.shape[0], dtype=bool)
        reach_all = fleet.reach_m
        self.last_aims = np.full((fleet.n, 3), np.nan)
        for i in sorted(np.flatnonzero(fleet.has_camera), key=lambda k: fleet.sysids[k]):  # obstacle rows: none
            reach = float(reach_all[i])
            d2 = (self.cells_xy[:, 0] - fleet.east[i]) ** 2 + (self.cells_xy[:, 1] - fleet.north[i]) ** 2
            near = np.flatnonzero((d2 <= reach * reach) & ~seen)
            if near.size == 0:
                continue
            uav = np.array([fleet.east[i], fleet.north[i], fleet.alt[i]])
            if fleet.pointable[i] > 0.5:
                ok = self._pointed_view(fleet, int(i), uav, near)
            else:
                ok = visible(uav[None, :], self.cells_xy[near], self.buildings, float(fleet.tan_fov[i]))
            seen[near[ok]] = True
        out = np.zeros((self.nx, self.ny), dtype=bool)
        out[self.support] = seen
        return out

    def _pointed_view(self, fleet: FleetState, i: int, uav: F64, near: NDArray[np.intp]) -> NDArray[np.bool_]:
        """Which of the cells ``near`` pointable camera ``i`` sees, aimed at the richest one it can see."""
        p = self.p[self.support][near]
        # the richest cells first; among equally rich ones (to 0.1 % of the richest) the nearest:
        # under the drivable-ground prior the cameras scan outward from below the aircraft, where
        # the canyons hide least, instead of from the grid's first corner in reach (downtown-pointable
        # seeds 0-3 in-process: 92.2 s against 73.8 s, one run 18 s)
        d2 = (self.cells_xy[near, 0] - uav[0]) ** 2 + (self.cells_xy[near, 1] - uav[1]) ** 2
        rich = np.round(p / max(float(p.max()), 1e-300), 3)
        order = np.lexsort((d2, -rich))[:AIM_CANDIDATES]
        cand = self.cells_xy[near[order]]
        tgt = np.column_stack([cand, np.full(len(cand), TARGET_HEIGHT_M)])
        clear = line_of_sight_clear(np.broadcast_to(uav, tgt.shape), tgt, self.buildings)
        if clear.any():
            aim = tgt[int(np.argmax(clear))]
            self.last_aims[i] = aim
            yaw, pitch = clamp_tilt(*pointing_to(uav, aim), float(fleet.max_tilt[i]))
        else:  # nothing in reach it can see: no aim, the gimbal's neutral (straight down)
            yaw, pitch = np.zeros(()), np.full((), NADIR_PITCH)
        seen: NDArray[np.bool_] = visible_pointed(uav[None, :], yaw, pitch, self.cells_xy[near], self.buildings,
                                                  math.atan(float(fleet.tan_fov[i])), float(fleet.max_range[i]))
        return seen

    def observe(self, fleet: FleetState) -> float:
        """Negative information from every camera now; returns the mass that was in view."""
        view = self.in_view(fleet)
        mass = float(self.p[view].sum())
        p = self.p.copy()
        p[view] *= self.p_miss
        self._set(p)
        return mass

    def _set(self, p: F64) -> None:
        total = float(p.sum())
        if not (math.isfinite(total) and total > 1e-300):
            self.reset_uniform()  # everything searched: start over (the target moved back in)
            return
        self.p = p / total

    # ------------------------------------------------------------------ queries

    def footprint_mass(self, radius_m: float, p: F64 | None = None) -> F64:
        """(nx, ny): the mass within ``radius_m`` of each cell (a camera overhead would cover it)."""
        k = disc_kernel(radius_m / self.cell_m)
        src = self.p if p is None else p
        mass: F64 = np.maximum(fftconvolve(src, k, mode="same"), 0.0)
        return mass
