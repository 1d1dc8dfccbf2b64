"""Following a decision's planned roll sequence between decisions (pure; sim time passed in).

The receding-horizon controller applies the first roll of each plan; between two decisions
(and when one is late) the setpoint stream walks along the latest plan, one roll per sample
time: the open-loop RHC fallback. A decision started early (to be ready at its sample
instant) does not cut the previous plan short: until its start time the previous plan goes
on. After a plan's last step there is nothing to stream, and the vehicle's own GUIDED
timeout takes over. While planning is paused the follower *holds* the roll commanded at the
pause instant.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable

__all__ = ["Plan", "PlanFollower"]

log = logging.getLogger(__name__)

#: (start sim time s, step s, rolls rad)
Plan = tuple[float, float, list[float]]


class PlanFollower:
    """The roll one vehicle is commanded, from the plans it was given."""

    def __init__(self, name: str = "uav") -> None:
        self.name = name
        self.roll_cmd: float | None = None  # the roll streamed last (or held while paused)
        self.plan: Plan | None = None
        self.prev_plan: Plan | None = None
        self.plan_steps_followed = 0

    def reset(self) -> None:
        """Forget everything (the vehicle left ACTIVE: never stream a stale roll)."""
        self.roll_cmd = None
        self.plan = self.prev_plan = None

    def set_plan(self, t0_s: float, step_s: float, rolls: Iterable[float]) -> bool:
        """Follow ``rolls`` from sim time ``t0_s``, ``step_s`` per step; False (refused) if not finite."""
        seq = [float(r) for r in rolls]
        if not seq or not all(math.isfinite(r) for r in seq):
            log.error("%s: refusing a plan with non-finite rolls", self.name)
            return False
        self.prev_plan = self.plan
        self.plan = (t0_s, step_s, seq)
        return True

    @staticmethod
    def roll_in(plan: Plan, t_s: float) -> float | None:
        """The roll ``plan`` holds at sim time ``t_s`` (None: before or after it)."""
        t0, step, seq = plan
        k = int(math.floor((t_s - t0) / step + 1e-9))
        return seq[k] if 0 <= k < len(seq) else None

    def roll_at(self, t_s: float) -> float | None:
        """The roll commanded at sim time ``t_s`` (None: no plan / plan exhausted)."""
        if self.plan is None:
            return self.roll_cmd
        if t_s < self.plan[0]:
            return None if self.prev_plan is None else self.roll_in(self.prev_plan, t_s)
        return self.roll_in(self.plan, t_s)

    def hold(self, now_s: float) -> None:
        """Planning paused: keep the roll commanded now (the vehicle circles)."""
        roll = self.current_roll(now_s) if self.plan is not None else self.roll_cmd
        self.plan = self.prev_plan = None
        self.roll_cmd = roll

    def current_roll(self, now_s: float) -> float | None:
        """The roll to stream at sim time ``now_s`` (see :meth:`roll_at`); also kept as ``roll_cmd``."""
        if self.plan is None:
            return self.roll_cmd  # None, or the held roll while planning is paused
        roll = self.roll_at(now_s)
        if roll is None and now_s < self.plan[0]:
            roll = self.plan[2][0]  # no earlier plan to follow: start the new one now
        if now_s >= self.plan[0] + self.plan[1]:
            self.plan_steps_followed = max(self.plan_steps_followed,
                                           int((now_s - self.plan[0]) // self.plan[1]))
        self.roll_cmd = roll
        return roll
