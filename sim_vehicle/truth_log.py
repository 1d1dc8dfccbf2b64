"""Truth log: one CSV row per sample time with the world's ground truth.

Rows are the sample times t = Ts, 2 Ts, ..., duration (Ts = the scenario's
``timing.sample_time_s``), each the state after one sample step; t = 0 is only the start. So
a 100 s run at Ts = 1 s has exactly 100 rows (``sim-vehicle --truth-log``, which writes up to
its ``--duration`` or ``--truth-duration``, and ``tools.experiment`` alike).

Columns (the contract shared by ``sim-vehicle --truth-log`` and ``tools.experiment``):
``t, target_x, target_y, visible`` then, for each UAV with system id i (1-based),
``uav{i}_x, uav{i}_y, uav{i}_z, uav{i}_roll_deg``; extra columns follow:
``target_vx, target_vy`` and ``uav{i}_yaw_deg, uav{i}_roll_cmd_deg, uav{i}_sees``.
``visible`` is 1 when at least one UAV sees the true target by the camera model.
With a pointable camera (``[sensor] gimbal = "pointable"``; the writer's ``pointable``) the
last columns are each camera's actual earth-frame pointing at the row's instant,
``uav{i}_cam_yaw_deg`` (the boresight's heading, clockwise from north, -180..180) and
``uav{i}_cam_pitch_deg`` (its elevation, -90 straight down), from which an outside check
re-derives what each camera saw (:func:`uavworld.camera.visible_pointed`, the scenario's half
angle and range). A nadir run's log has no such columns: it is byte for byte what it was.
Rows are flushed as they are written, so a killed run keeps every finished row.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import TextIO

from sim_vehicle.world import World

__all__ = ["TruthLogWriter", "truth_log_header"]


def truth_log_header(n_uavs: int, pointable: bool = False) -> list[str]:
    """The truth log's column names for ``n_uavs`` UAVs, with the cameras' pointing if ``pointable``."""
    cols = ["t", "target_x", "target_y", "visible"]
    for i in range(1, n_uavs + 1):
        cols += [f"uav{i}_x", f"uav{i}_y", f"uav{i}_z", f"uav{i}_roll_deg"]
    cols += ["target_vx", "target_vy"]
    for i in range(1, n_uavs + 1):
        cols += [f"uav{i}_yaw_deg", f"uav{i}_roll_cmd_deg", f"uav{i}_sees"]
    if pointable:
        for i in range(1, n_uavs + 1):
            cols += [f"uav{i}_cam_yaw_deg", f"uav{i}_cam_pitch_deg"]
    return cols


class TruthLogWriter:
    """Write truth rows for a :class:`World` to ``path`` (line-buffered, flushed per row).

    ``pointable``: the world's cameras are pointable (``World.pointable``): the rows end with
    their pointing (module docstring).
    """

    def __init__(self, path: str | Path, n_uavs: int, *, pointable: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.n_uavs = n_uavs
        self.pointable = bool(pointable)
        self._fh: TextIO = open(self.path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._w = csv.writer(self._fh)
        self._w.writerow(truth_log_header(n_uavs, self.pointable))
        self._fh.flush()
        self.rows = 0

    def write(self, world: World) -> bool:
        """Append the row for the world's current instant; returns the ``visible`` flag."""
        tgt, vel = world.target_state()
        sees = world.visibility()
        row: list[object] = [f"{world.t_s:.3f}", f"{tgt[0]:.3f}", f"{tgt[1]:.3f}", int(sees.any())]
        for i in range(self.n_uavs):
            row += [f"{world.east[i]:.3f}", f"{world.north[i]:.3f}", f"{world.altitude[i]:.3f}",
                    f"{math.degrees(world.roll[i]):.4f}"]
        row += [f"{vel[0]:.4f}", f"{vel[1]:.4f}"]
        for i in range(self.n_uavs):
            row += [f"{math.degrees(world.yaw[i]):.4f}", f"{math.degrees(world.roll_cmd[i]):.4f}", int(sees[i])]
        if self.pointable:
            pointing = world.pointing()
            for i in range(self.n_uavs):
                row += [f"{math.degrees(pointing[i, 0]):.4f}", f"{math.degrees(pointing[i, 1]):.4f}"]
        self._w.writerow(row)
        self._fh.flush()
        self.rows += 1
        return bool(sees.any())

    def close(self) -> None:
        """Close the file (idempotent)."""
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> TruthLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
