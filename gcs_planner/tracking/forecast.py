"""The target forecast: the tracks over the horizon that the cost scores a plan against (pure numpy).

[ours] The paper's cost scores the predicted mean only, so a plan that keeps the target at a
footprint's edge on the mean forecast looks as good as a robust one, and a turn of the target
at a street corner can leave the whole fleet behind it. :func:`target_hypotheses` adds
tracks around the mean; the cost (:class:`gcs_planner.planning.cost.HorizonProblem`) scores
a plan against their weighted mean. The kinds (:data:`FORECASTS`):

- ``"mean"``: the paper, the estimator's predicted mean only;
- ``"sigma"``: per step j, the points ``mean +- spread sqrt(lambda_k) e_k`` on the
  eigenvectors of the predicted position covariance P_j (docs/method.md §5: "average
  visibility over 5 sigma points");
- ``"turns"``: constant-turn-rate tracks from the current estimate (position and velocity)
  that turn by +-angle over the window, for each angle of ``forecast_turns_deg``;
- ``"streets"`` (the planner's default, :class:`gcs_planner.planning.rhc.PlannerConfig`): the
  next left and right turn along the map's free ground (:mod:`gcs_planner.tracking.streets`),
  a side that has none (no opening ahead, or open already: an intersection) taking the
  "turns" track of that side.

Why the turning tracks: nearly every long loss of the target began with the fleet past the
target and heading away from it, often right after it turned, which a mean-only look-ahead
does not see coming. The measurements behind the choice of kind and default are in
docs/results/design-notes.md ("Target forecast").
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from gcs_planner.tracking.streets import StreetMap
from uavworld.arrays import F64

__all__ = ["FORECASTS", "ForecastSettings", "target_hypotheses"]

#: The target forecasts the cost can average over (``PlannerConfig.forecast``).
FORECASTS = ("mean", "sigma", "turns", "streets")


class ForecastSettings(Protocol):
    """The forecast fields of the planner's config (:class:`gcs_planner.planning.rhc.PlannerConfig`)."""

    @property
    def forecast(self) -> str:
        """One of :data:`FORECASTS`."""

    @property
    def forecast_spread(self) -> float:
        """Sigma points at +-spread x the standard deviation along each axis ("sigma")."""

    @property
    def forecast_turns_deg(self) -> tuple[float, ...]:
        """Total turn over the window of each pair of turn hypotheses, deg ("turns", "streets")."""

    @property
    def forecast_mean_weight(self) -> float:
        """Weight of the mean forecast; the other hypotheses share the rest."""


def target_hypotheses(cfg: ForecastSettings, xs: F64, Ps: F64, x0: F64, dt_s: float,
                      streets: StreetMap | None = None) -> tuple[F64, F64]:
    """(H, S, 2) target hypotheses over the S steps of ``xs`` and their (H,) weights.

    Hypothesis 0 is the mean (weight ``forecast_mean_weight``), the others share the remaining
    weight equally (see the module doc for the kinds).

    Args:
        cfg: the forecast settings.
        xs: (S, >=4) predicted states [x, y, vx, vy, ...] at steps 1..S (ENU m, m/s).
        Ps: (S, >=2, >=2) their covariances.
        x0: (>=4,) the current estimate.
        dt_s: step length, s.
        streets: the map's free ground ("streets"; None: the "turns" tracks on both sides).
    """
    mean = np.asarray(xs, dtype=np.float64)[:, :2]
    S = mean.shape[0]
    hyps = [mean]
    if cfg.forecast == "sigma":
        cov = np.asarray(Ps, dtype=np.float64)[:, :2, :2]
        lam, vec = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))  # (S, 2), (S, 2, 2)
        half = cfg.forecast_spread * np.sqrt(np.maximum(lam, 0.0))  # (S, 2)
        for k in range(2):
            off = vec[:, :, k] * half[:, k : k + 1]
            hyps += [mean + off, mean - off]
    elif cfg.forecast in ("turns", "streets"):
        # "streets": the next left (+1) and right (-1) turn along the street network
        # (gcs_planner.tracking.streets); a side without one gets the constant-rate turns of "turns"
        street = streets.hypotheses(x0[:2], x0[2:4], S, dt_s) if (cfg.forecast == "streets" and streets is not None) else {}
        p0 = np.asarray(x0[:2], dtype=np.float64)
        v0 = np.asarray(x0[2:4], dtype=np.float64)
        t = dt_s * np.arange(1, S + 1)
        for ang in cfg.forecast_turns_deg:
            for sign in (1.0, -1.0):
                if int(sign) in street:
                    if ang == cfg.forecast_turns_deg[0]:
                        hyps.append(street[int(sign)])
                    continue
                w = sign * math.radians(ang) / (S * dt_s)  # rad/s, counter-clockwise in ENU
                if abs(w) < 1e-9:
                    continue
                c, s_ = np.cos(w * t), np.sin(w * t)
                # integral of R(w tau) v0 from 0 to t
                ix = (s_ * v0[0] - (1.0 - c) * v0[1]) / w
                iy = ((1.0 - c) * v0[0] + s_ * v0[1]) / w
                hyps.append(p0 + np.column_stack([ix, iy]))
    H = len(hyps)
    q = np.full(H, (1.0 - cfg.forecast_mean_weight) / max(H - 1, 1))
    q[0] = cfg.forecast_mean_weight if H > 1 else 1.0
    return np.stack(hyps), q
