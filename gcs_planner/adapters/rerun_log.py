"""Rerun output adapter of the ground station: what the planner knows, in 3D and as plots.

The simulator logs the ground truth into the same recording (``sim_vehicle.rerun_truth``);
both use application id ``cotrack`` and the run's recording id, so one viewer shows truth
and estimate together. Sinks (``--rerun spawn | connect[=URL] | save=PATH.rrd | serve``) and
the one-file merge are in :mod:`protocol.rerun_sinks` (re-exported here).

Timelines: ``sim_time`` (duration, seconds of the vehicles' sim clock) on every row;
``decision`` (sequence, 0, 1, ...) on the rows written by :meth:`RerunLogger.log_decision`.

Entity paths, their archetypes and the default blueprint (3D view on the left; cost,
visibility, separation, roll commands, decision time and the event log on the right; time
panel on ``sim_time``, sent with the recording when ``blueprint=True``) are in
:mod:`gcs_planner.adapters.rerun_entities`; the pure geometry (attitude, footprint circle,
covariance ellipse) in :mod:`gcs_planner.adapters.rerun_geometry`.

Frames: ``UavObs.yaw_rad`` is the NED heading (from north, clockwise); the ENU heading
used for the pose is ``pi/2 - yaw``, and positive roll (right bank) is a positive
rotation about the body's forward axis in the FLU body frame (see
:func:`gcs_planner.adapters.rerun_geometry.attitude_quaternion_xyzw`).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from gcs_planner.adapters import rerun_entities as entity
from gcs_planner.adapters.rerun_geometry import (
    attitude_quaternion_xyzw,
    camera_frame_enu,
    covariance_ellipse,
    footprint_circle,
)
from gcs_planner.contract import Decision, TargetFix, UavObs
from gcs_planner.planning.fleet_state import is_obstacle
from protocol.rerun_layout import EVENTS, SIM_TIME, log_map_static, text_log_level
from protocol.rerun_merge import merge_recordings, part_path
from protocol.rerun_sinks import (
    OpenedStream,
    RerunSinkError,
    SinkSpec,
    close_stream,
    new_recording_id,
    open_stream,
    parse_sink_spec,
    parse_sink_specs,
)
from uavworld.arrays import F64
from uavworld.map import CityMap
from uavworld.visibility import TARGET_HEIGHT_M, in_footprint, line_of_sight_clear

__all__ = [
    "RerunLogger",
    "RerunSinkError",
    "SinkSpec",
    "merge_recordings",
    "new_recording_id",
    "parse_sink_spec",
    "parse_sink_specs",
    "part_path",
]

log = logging.getLogger(__name__)

_GREEN, _RED, _GREY = [40, 200, 60], [230, 50, 40], [150, 150, 150]
_PALETTE = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [148, 103, 189], [140, 86, 75],
            [227, 119, 194], [188, 189, 34], [23, 190, 207]]


class RerunLogger:
    """The ground station's Rerun adapter. Every method is a no-op when disabled.

    Args:
        opened: a stream from :func:`open_stream` (None: disabled).
        trail_s: trail length, seconds of sim time.
        trail_dt_s: minimum sim-time spacing of trail points (keeps recordings small).
        max_pair_series: per-pair distance series only for fleets up to this size
            (``/metrics/separation/min`` is always logged).
    """

    def __init__(self, opened: OpenedStream | None, *, trail_s: float = 30.0, trail_dt_s: float = 0.5,
                 max_pair_series: int = 10) -> None:
        self._opened = opened
        self._rec = opened.stream if opened is not None else None
        self._trail_s = float(trail_s)
        self._trail_dt_s = float(trail_dt_s)
        self._max_pair_series = int(max_pair_series)
        self._trails: dict[int, deque[tuple[float, float, float, float]]] = {}
        self._seen: set[int] = set()
        self._buildings: F64 = np.zeros((0, 5))
        self._min_sep_m = 50.0
        self._est: F64 | None = None
        self._fixes_since_decision = 0
        self._last_event_t = -math.inf
        self._n_decisions = 0
        self._styled: set[str] = set()
        self._searching = False
        self.skipped_uavs = 0

    @classmethod
    def from_specs(
        cls,
        specs: Sequence[str | SinkSpec],
        recording_id: str,
        *,
        app: str = "planner",
        blueprint: bool = True,
        strict: bool = False,
        env: Mapping[str, str] | None = None,
    ) -> RerunLogger:
        """Open the ``--rerun`` sinks (empty ``specs``: a disabled logger).

        Args:
            specs: ``--rerun`` values, e.g. ``["spawn", "save=run.planner.rrd"]``.
            recording_id: the run's recording id (shared with the simulator).
            app: ``"planner"`` or ``"sim"``; only names the process in notices.
            blueprint: send :func:`default_blueprint` with the recording.
            strict: make logging mistakes raise (tests).
            env: environment for the display check (default ``os.environ``).

        Raises:
            RerunSinkError: a bad spec or a sink that cannot be opened.
        """
        if not specs:
            return cls(None)  # disabled: do not even import rerun
        opened = open_stream(specs, recording_id, blueprint=entity.default_blueprint() if blueprint else None,
                             strict=strict, env=env)
        if opened is not None:
            opened.notices[:] = [f"[{app}] {n}" for n in opened.notices]
        return cls(opened)

    # -------------------------------------------------------------- helpers

    @property
    def enabled(self) -> bool:
        """True when a recording is open (every method is a no-op otherwise)."""
        return self._rec is not None

    @property
    def notices(self) -> list[str]:
        """User-facing lines about the sinks (no display, web viewer URL...) for the CLI to print."""
        return list(self._opened.notices) if self._opened is not None else []

    @property
    def web_url(self) -> str | None:
        """The web viewer's URL with the ``serve`` sink, else None."""
        return self._opened.web_url if self._opened is not None else None

    def _time(self, t_s: float, decision: int | None = None) -> None:
        assert self._rec is not None  # every caller returned early without a recording
        self._rec.reset_time()
        self._rec.set_time(SIM_TIME, duration=float(t_s))
        if decision is not None:
            self._rec.set_time(entity.DECISION, sequence=decision)

    def _style(self, path: str, name: str, color: Sequence[int] | None = None) -> None:
        if path in self._styled:
            return
        import rerun as rr

        kw: dict[str, Any] = {"names": [name]}
        if color is not None:
            kw["colors"] = [list(color)]
        assert self._rec is not None
        self._rec.log(path, rr.SeriesLines(**kw), static=True)
        self._styled.add(path)

    def _scalar(self, path: str, value: float, name: str, color: Sequence[int] | None = None) -> None:
        import rerun as rr

        if not math.isfinite(value):
            return
        self._style(path, name, color)
        assert self._rec is not None
        self._rec.log(path, rr.Scalars(float(value)))

    @staticmethod
    def _color(sysid: int) -> list[int]:
        return _PALETTE[(sysid - 1) % len(_PALETTE)]

    # -------------------------------------------------------------- static scene

    def log_scenario(self, scenario: CityMap) -> None:
        """Static scene (ENU axes, buildings, area); also sets the buildings for the LOS test."""
        self._buildings = np.asarray(scenario.buildings, dtype=np.float64).reshape(-1, 5)
        self._min_sep_m = float(scenario.vehicle.min_separation_m)
        if self._rec is None:
            return
        log_map_static(self._rec, scenario)

    # -------------------------------------------------------------- per telemetry sample

    def log_uavs(self, t_s: float, uavs: Sequence[UavObs]) -> None:
        """Pose, trail, footprint, line of sight, reported roll, pairwise distances."""
        if self._rec is None:
            return
        import rerun as rr

        rec = self._rec
        self._time(t_s)
        good: list[UavObs] = []
        for u in uavs:
            if not all(math.isfinite(v) for v in (u.east, u.north, u.alt_m, u.yaw_rad, u.roll_rad)):
                self.skipped_uavs += 1
                continue
            good.append(u)
        for u in good:
            root = f"{entity.UAV}/{u.sysid}"
            color = self._color(u.sysid)
            if u.sysid not in self._seen:
                rec.log(f"{root}/pose/airframe", rr.Boxes3D(
                    centers=[[0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], half_sizes=[[7.0, 0.9, 0.9], [1.5, 9.0, 0.25]],
                    colors=[color, color], fill_mode=rr.components.FillMode.Solid,
                    labels=[f"UAV {u.sysid}", ""]), static=True)
                self._seen.add(u.sysid)
            pos = [u.east, u.north, u.alt_m]
            rec.log(f"{root}/pose", rr.Transform3D(
                translation=pos, quaternion=rr.Quaternion(xyzw=attitude_quaternion_xyzw(u.roll_rad, 0.0, u.yaw_rad))))
            trail = self._trails.setdefault(u.sysid, deque())
            if not trail or t_s - trail[-1][0] >= self._trail_dt_s or t_s < trail[-1][0]:
                if trail and t_s < trail[-1][0]:
                    trail.clear()  # sim clock went backwards (a restarted vehicle)
                trail.append((float(t_s), u.east, u.north, u.alt_m))
                while trail and trail[0][0] < t_s - self._trail_s:
                    trail.popleft()
                if len(trail) >= 2:
                    rec.log(f"{root}/trail", rr.LineStrips3D([np.array([p[1:] for p in trail])],
                                                             radii=0.6, colors=[color]))
                r = u.alt_m * u.tan_fov
                if math.isfinite(r) and r > 0:
                    rec.log(f"{root}/footprint", rr.LineStrips3D([footprint_circle(u.east, u.north, r)],
                                                                 radii=0.5, colors=[color]))
            if self._est is not None:
                tgt = np.array([self._est[0], self._est[1], TARGET_HEIGHT_M])
                cone = bool(in_footprint(np.array([u.east, u.north]), u.alt_m, self._est[:2], u.tan_fov))
                clear = bool(line_of_sight_clear(np.array(pos), tgt, self._buildings)) if len(self._buildings) else True
                c = _GREEN if (cone and clear) else (_RED if not clear else _GREY)
                rec.log(f"{root}/los", rr.LineStrips3D([np.array([pos, tgt])], radii=0.4, colors=[c]))
            self._scalar(f"{entity.M_ROLL}/{u.sysid}", math.degrees(u.roll_rad), f"roll UAV {u.sysid}", color)
            wind = math.hypot(getattr(u, "wind_east_mps", 0.0), getattr(u, "wind_north_mps", 0.0))
            if math.isfinite(wind):
                self._scalar(f"{entity.M_WIND}/{u.sysid}", wind, f"wind estimate UAV {u.sysid}", color)
        if len(good) >= 2:
            srt = sorted(good, key=lambda o: o.sysid)
            d_min = math.inf
            for i, a in enumerate(srt):
                for b in srt[i + 1:]:
                    d = math.dist((a.east, a.north, a.alt_m), (b.east, b.north, b.alt_m))
                    d_min = min(d_min, d)
                    if len(srt) <= self._max_pair_series:
                        self._scalar(f"{entity.M_SEP}/{a.sysid}-{b.sysid}", d, f"UAV {a.sysid}-{b.sysid}")
            self._scalar(f"{entity.M_SEP}/min", d_min, "min distance (reported)", [0, 0, 0])
            self._scalar(f"{entity.M_SEP}/limit", self._min_sep_m, "safety distance", _RED)

    # -------------------------------------------------------------- per decision

    def log_cameras(self, t_s: float, uavs: Sequence[UavObs], pointing: Mapping[int, tuple[float, float]]) -> None:
        """Each pointable camera's frustum where it actually looks (``GIMBAL_DEVICE_ATTITUDE_STATUS``).

        ``pointing``: sysid -> earth-frame (yaw, pitch), rad. Entity ``/world/uav/<id>/camera``:
        a Transform3D at the UAV (earth-stabilised, not under the airframe's pose) whose axes
        are the camera's (:func:`~gcs_planner.adapters.rerun_geometry.camera_frame_enu`), and
        ``.../camera/image`` a Pinhole (RDF) of the camera's cone, its image plane where the
        boresight meets the ground (at most 600 m out), so the frustum ends on the street.
        """
        if self._rec is None:
            return
        import rerun as rr

        self._time(t_s)
        for u in uavs:
            yp = pointing.get(u.sysid)
            if yp is None or not all(math.isfinite(v) for v in (u.east, u.north, u.alt_m, yp[0], yp[1], u.tan_fov)):
                continue
            root = f"{entity.UAV}/{u.sysid}/camera"
            self._rec.log(root, rr.Transform3D(translation=[u.east, u.north, u.alt_m],
                                               mat3x3=camera_frame_enu(yp[0], yp[1])))
            down = max(-math.sin(yp[1]), 1e-3)
            self._rec.log(f"{root}/image", rr.Pinhole(
                fov_y=2.0 * math.atan(u.tan_fov), aspect_ratio=1.0, camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=min(u.alt_m / down, 600.0), color=self._color(u.sysid)))

    def log_decision(self, decision: Decision, uavs: Sequence[UavObs] = (), *, detected: bool | None = None) -> None:
        """Planned horizons, target estimate + covariance + prediction, cost, times, roll commands.

        Args:
            decision: what the planner returned.
            uavs: the observations it planned from (their altitude draws the plan in 3D).
            detected: visibility as the ground station knows it; default: True when
                :meth:`log_fix` was called since the previous decision.
        """
        seen = self._fixes_since_decision > 0 if detected is None else bool(detected)
        self._fixes_since_decision = 0
        est = np.asarray(decision.target_est, dtype=np.float64)
        if est.shape[0] >= 2 and np.all(np.isfinite(est[:2])):
            self._est = est[:2].copy()
        if self._rec is None:
            return
        import rerun as rr

        rec = self._rec
        self._time(decision.t_s, self._n_decisions)
        self._n_decisions += 1
        alt = {u.sysid: (u.alt_m, (u.east, u.north)) for u in uavs}
        obstacles = {u.sysid for u in uavs if is_obstacle(u)}  # predicted, never commanded
        paths = np.asarray(decision.predicted_paths, dtype=np.float64)
        for i, sid in enumerate(decision.sysids):
            if i >= len(paths):
                break
            if sid in obstacles:
                continue
            z, start = alt.get(sid, (float("nan"), None))
            if not math.isfinite(z):
                z = 200.0
            pts = paths[i]
            if start is not None:
                pts = np.vstack([np.asarray(start)[None, :], pts])
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            if len(pts) >= 2:
                rec.log(f"{entity.UAV}/{sid}/plan", rr.LineStrips3D([np.column_stack([pts, np.full(len(pts), z)])],
                                                             radii=0.8, colors=[self._color(sid)]))
            if i < len(decision.roll_cmd):
                self._scalar(f"{entity.M_ROLL_CMD}/{sid}", math.degrees(float(decision.roll_cmd[i])),
                             f"roll cmd UAV {sid}", self._color(sid))
        if self._est is not None:
            p = [float(self._est[0]), float(self._est[1]), TARGET_HEIGHT_M]
            rec.log(entity.TARGET_EST, rr.Points3D([p], radii=3.5, colors=[40, 90, 230], labels=["estimate"]))
            cov = np.asarray(decision.target_est_cov, dtype=np.float64)
            if cov.shape[0] >= 2 and np.all(np.isfinite(cov[:2, :2])):
                half, q = covariance_ellipse(cov[:2, :2])
                rec.log(entity.TARGET_COV, rr.Ellipsoids3D(centers=[p], half_sizes=[[half[0], half[1], 0.5]],
                                                    quaternions=[rr.Quaternion(xyzw=q)], colors=[40, 90, 230, 90],
                                                    fill_mode=rr.components.FillMode.MajorWireframe))
        pred = np.asarray(decision.target_pred, dtype=np.float64).reshape(-1, 2)
        pred = pred[np.all(np.isfinite(pred), axis=1)]
        if len(pred) >= 2:
            rec.log(entity.TARGET_PRED, rr.LineStrips3D([np.column_stack([pred, np.full(len(pred), TARGET_HEIGHT_M)])],
                                                 radii=0.6, colors=[40, 90, 230]))
        info = decision.info if isinstance(decision.info, dict) else {}
        hyp = np.asarray(info.get("target_hypotheses", np.zeros((0, 0, 2))), dtype=np.float64)
        if hyp.ndim == 3 and hyp.shape[0] > 0 and hyp.shape[2] == 2 and np.all(np.isfinite(hyp)):
            zcol = np.full((hyp.shape[1], 1), TARGET_HEIGHT_M)  # the turning tracks the cost also scores
            rec.log(entity.TARGET_HYP, rr.LineStrips3D([np.hstack([h, zcol]) for h in hyp], radii=0.4,
                                                colors=[120, 150, 240, 160]))
        self._log_search(info)
        self._log_roll_models(info.get("roll_model"))
        self._scalar(entity.M_COST, float(decision.cost), "cost")
        self._scalar(entity.M_DT, float(decision.solve_s), "decision time (s)")
        self._scalar(entity.M_NFEV, float(decision.nfev), "cost evaluations")
        self._scalar(entity.M_DETECTED, 1.0 if seen else 0.0, "detected (ground station)", [40, 90, 230])

    def _log_roll_models(self, models: object) -> None:
        """Each vehicle's identified roll model (``Decision.info["roll_model"]``) as scalars under its entity."""
        if not isinstance(models, Mapping):
            return
        for sid, m in models.items():
            if not isinstance(m, Mapping):
                continue
            for key in entity.ROLL_MODEL_SCALARS:
                v = m.get(key)
                if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                    self._scalar(f"{entity.UAV}/{sid}/{entity.ROLL_MODEL}/{key}", float(v), f"{key} UAV {sid}")

    def _log_search(self, info: Mapping[str, object]) -> None:
        """The belief's richest cells (orange, radius by mass) and the search goals; cleared after."""
        import rerun as rr

        assert self._rec is not None
        cells = np.asarray(info.get("search_cells", np.zeros((0, 3))), dtype=np.float64)
        goals = np.asarray(info.get("search_goals", np.zeros((0, 2))), dtype=np.float64)
        if not info.get("search"):
            if self._searching:
                self._rec.log(entity.SEARCH, rr.Clear(recursive=True))
            self._searching = False
            return
        self._searching = True
        if cells.ndim == 2 and cells.shape[1] == 3 and len(cells) and np.all(np.isfinite(cells)):
            r = 2.0 + 8.0 * np.sqrt(cells[:, 2] / max(float(cells[:, 2].max()), 1e-12))
            self._rec.log(f"{entity.SEARCH}/belief", rr.Points3D(np.column_stack([cells[:, :2], np.ones(len(cells))]),
                                                          radii=r, colors=[250, 150, 30, 150]))
        if goals.ndim == 2 and goals.shape[1] == 2 and len(goals) and np.all(np.isfinite(goals)):
            self._rec.log(f"{entity.SEARCH}/goals", rr.Points3D(np.column_stack([goals, np.ones(len(goals))]), radii=12.0,
                                                         colors=[250, 90, 20], labels=[f"goal {k + 1}" for k in range(len(goals))]))

    def log_fix(self, fix: TargetFix) -> None:
        """A camera geolocation fix (the raw measurement, before filtering)."""
        self._fixes_since_decision += 1
        if self._rec is None:
            return
        import rerun as rr

        p = np.asarray(fix.position, dtype=np.float64)
        if p.shape[0] < 2 or not np.all(np.isfinite(p[:2])):
            return
        # One entity per UAV: a fix is stamped with its own link's telemetry time, so each
        # UAV's fixes are in sim-time order while the fleet's interleave (Rerun marks an
        # entity whose rows go back in time as unsorted).
        self._time(fix.t_s)
        self._rec.log(f"{entity.TARGET_FIXES}/{fix.sysid}", rr.Points3D([[p[0], p[1], TARGET_HEIGHT_M]], radii=1.5,
                                                colors=[self._color(fix.sysid)], labels=[f"fix UAV {fix.sysid}"]))

    # -------------------------------------------------------------- events and free metrics

    def log_event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """An event line (vehicle lost/regained, method switched, paused...) on ``/events/planner``.

        Events come from several places (link transitions seen by the observer's loop at the
        clock's "now", decisions at their planned instant, losses at their own time), a few
        milliseconds of sim time out of order; each is logged at no earlier a time than the
        previous one, so the entity stays sorted on ``sim_time``.
        """
        if self._rec is None:
            return
        import rerun as rr

        t_s = max(float(t_s), self._last_event_t)
        self._last_event_t = t_s
        self._time(t_s)
        self._rec.log(f"{EVENTS}/planner", rr.TextLog(text, level=text_log_level(level)))

    def log_metrics(self, t_s: float, **scalars: float) -> None:
        """Free-form scalars as ``/metrics/<name>`` (non-finite values are skipped)."""
        if self._rec is None:
            return
        self._time(t_s)
        for name, value in scalars.items():
            try:
                v = float(value)
            except (TypeError, ValueError):
                log.debug("rerun: metric %s=%r is not a number, skipped", name, value)
                continue
            self._scalar(f"/metrics/{name}", v, name)

    def close(self) -> None:
        """Flush and detach every sink (files get their footer). Idempotent."""
        if self._rec is None:
            return
        rec, self._rec = self._rec, None
        close_stream(rec)
