"""The simulator's side of the run's Rerun recording: ground truth.

``sim-vehicle --rerun SINK ... --rerun-recording-id ID`` logs, at the sample rate, what
only the simulator knows; the ground station (``gcs_planner.adapters.rerun_log``) logs
into the same application id and recording id, so one view shows truth beside estimate.
See :mod:`protocol.rerun_sinks` for the sink specs and :mod:`protocol.rerun_merge` for how
the two parts become one ``.rrd`` file.

Entities written here (all on the ``sim_time`` timeline, duration seconds of sim time):

- ``/world/target/truth``: Points3D, the true target position.
- ``/world/target/truth_trail``: LineStrips3D, the true target's recent path.
- ``/world/truth/uav/<sysid>``: Points3D, each UAV's true position (small, grey), so a
  lagging or lost telemetry link shows as a gap between truth and the reported pose.
- ``/world/truth/boresight/<sysid>`` (pointable gimbal only): LineStrips3D, where each camera
  truly looks: its boresight from the UAV to the target's sight height (``TARGET_HEIGHT_M``),
  cut at the recognition range ``max_range_m`` (green while that camera sees the target, grey
  otherwise), beside the frustum the ground station draws from the reported attitude.
- ``/metrics/visibility/truth``: Scalars 0/1, some UAV's camera sees the true target.
- ``/metrics/separation/truth_min``: Scalars, smallest true inter-UAV distance, metres.
- ``/events/sim``: TextLog.
- Static scene (only with ``city=``; the planner normally logs it): see
  :func:`log_map_static`.

The functions here are thin: they read a :class:`~sim_vehicle.world.World` and log.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Mapping, Sequence

import numpy as np

from protocol.rerun_layout import (
    EVENTS,
    SEP_TRUTH_MIN,
    SIM_TIME,
    TARGET_TRUTH,
    TARGET_TRUTH_TRAIL,
    TRUTH_BORESIGHT,
    TRUTH_UAV,
    VIS_TRUTH,
    log_map_static,
    text_log_level,
)
from protocol.rerun_sinks import OpenedStream, SinkSpec, close_stream, open_stream
from sim_vehicle.world import World
from uavworld.camera import boresight
from uavworld.map import CityMap
from uavworld.visibility import TARGET_HEIGHT_M

__all__ = ["TruthRecorder", "boresight_segments"]

log = logging.getLogger(__name__)

def boresight_segments(world: World) -> list[np.ndarray]:
    """Each camera's true boresight as a (2, 3) segment: the UAV to the target's sight height or the range."""
    pos, look = world.positions, boresight(world.pointing()[:, 0], world.pointing()[:, 1])
    out = []
    for i in range(world.n):
        down = -float(look[i, 2])
        length = world.max_range_m
        if down > 1e-9:
            length = min(length, max(0.0, float(pos[i, 2]) - TARGET_HEIGHT_M) / down)
        out.append(np.stack([pos[i], pos[i] + length * look[i]]))
    return out


class TruthRecorder:
    """Logs a :class:`World`'s ground truth into the run's recording.

    Cheap when disabled: with no usable sink every method returns at once.

    Args:
        opened: the stream from :func:`~protocol.rerun_sinks.open_stream` (or None).
        scenario: if given, the static scene is logged too (useful when the simulator
            records alone; the planner logs it otherwise).
        trail_s: length of the target truth trail, seconds of sim time.
        sysids: MAVLink system id of each world UAV index (default ``index + 1``, as in
            the truth log).
    """

    def __init__(self, opened: OpenedStream | None, *, city: CityMap | None = None,
                 trail_s: float = 30.0, sysids: Sequence[int] | None = None) -> None:
        self._opened = opened
        self._rec = opened.stream if opened is not None else None
        self._trail: deque[tuple[float, float, float]] = deque()
        self._trail_s = float(trail_s)
        self._sysids = tuple(int(x) for x in sysids) if sysids is not None else None
        self._styled = False
        self.rows = 0
        if self._rec is not None and city is not None:
            log_map_static(self._rec, city)

    @classmethod
    def from_specs(
        cls,
        specs: Sequence[str | SinkSpec],
        recording_id: str,
        *,
        city: CityMap | None = None,
        sysids: Sequence[int] | None = None,
        strict: bool = False,
        env: Mapping[str, str] | None = None,
    ) -> TruthRecorder:
        """Open the ``--rerun`` sinks for the simulator side (no blueprint: the planner sends it).

        Raises:
            protocol.rerun_sinks.RerunSinkError: a bad spec or a sink that cannot open.
        """
        if not specs:
            return cls(None)
        return cls(open_stream(specs, recording_id, blueprint=None, strict=strict, env=env),
                   city=city, sysids=sysids)

    @property
    def enabled(self) -> bool:
        """True when a recording stream is open (False: every requested sink was skipped)."""
        return self._rec is not None

    @property
    def notices(self) -> list[str]:
        """User-facing lines about the sinks (for the CLI to print)."""
        return list(self._opened.notices) if self._opened is not None else []

    def _time(self, t_s: float) -> None:
        assert self._rec is not None  # callers return early without a recording
        self._rec.reset_time()
        self._rec.set_time(SIM_TIME, duration=float(t_s))

    def log_truth(self, world: World) -> None:
        """Log the world's current instant (call at the sample rate)."""
        if self._rec is None:
            return
        import rerun as rr

        rec = self._rec
        if not self._styled:
            rec.log(VIS_TRUTH, rr.SeriesLines(names=["visible (truth)"], colors=[[40, 170, 60]]), static=True)
            rec.log(SEP_TRUTH_MIN, rr.SeriesLines(names=["min separation (truth)"], colors=[[60, 60, 60]]),
                    static=True)
            self._styled = True
        t = float(world.t_s)
        self._time(t)
        tgt, _vel = world.target_state()
        p = (float(tgt[0]), float(tgt[1]), 0.5)
        rec.log(TARGET_TRUTH, rr.Points3D([p], radii=4.0, colors=[230, 40, 40], labels=["target (truth)"]))
        self._trail.append((t, p[0], p[1]))
        while self._trail and self._trail[0][0] < t - self._trail_s:
            self._trail.popleft()
        if len(self._trail) >= 2:
            strip = np.array([[x, y, 0.5] for _, x, y in self._trail])
            rec.log(TARGET_TRUTH_TRAIL, rr.LineStrips3D([strip], radii=0.8, colors=[230, 40, 40]))
        pos = world.positions
        for i in range(world.n):
            sid = self._sysids[i] if self._sysids is not None and i < len(self._sysids) else i + 1
            rec.log(f"{TRUTH_UAV}/{sid}", rr.Points3D([pos[i]], radii=2.0, colors=[120, 120, 120]))
        sees = world.visibility()
        if world.pointable:
            for i, seg in enumerate(boresight_segments(world)):
                sid = self._sysids[i] if self._sysids is not None and i < len(self._sysids) else i + 1
                rec.log(f"{TRUTH_BORESIGHT}/{sid}", rr.LineStrips3D([seg], radii=0.6,
                                                                    colors=[40, 170, 60] if sees[i] else [150, 150, 150]))
        rec.log(VIS_TRUTH, rr.Scalars(float(sees.any())))
        if world.n >= 2:
            d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
            iu = np.triu_indices(world.n, 1)
            rec.log(SEP_TRUTH_MIN, rr.Scalars(float(d[iu].min())))
        self.rows += 1

    def log_event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """A simulator event (vehicle killed, link lost...) as a text log line."""
        if self._rec is None:
            return
        import rerun as rr

        self._time(t_s)
        self._rec.log(f"{EVENTS}/sim", rr.TextLog(text, level=text_log_level(level)))

    def close(self) -> None:
        """Flush and detach every sink (the file gets its footer). Idempotent."""
        if self._rec is None:
            return
        rec, self._rec = self._rec, None
        close_stream(rec)
