"""Each vehicle's identified roll model and separation margin, refreshed at every decision (pure).

[ours] :class:`RollTracker` is what the ground station (live, :mod:`gcs_planner.decision_loop`)
and the in-process closed loop (:mod:`tools.closed_loop.loop`) both run, from what a ground
station sees and nothing else: the roll setpoints it sent and the vehicles' ``ATTITUDE``
reports feed one :class:`~gcs_planner.fleet.roll_model.RollModelEstimator` per vehicle, and the
decisions' own predictions are checked against the next reported positions. At each decision
:meth:`RollTracker.apply` writes three fields of the vehicles' :class:`~gcs_planner.contract.UavObs`
that the planner's roll-outs use (:mod:`gcs_planner.planning.cost_kernel`):

- ``roll_lag_s``: the fitted delay + time constant (:attr:`RollModel.lag_s`) once the fit is
  trustworthy (``min_fit_samples`` grid samples of a moving command, the estimator's own
  excitation test); until then the advertised roll loop (``RLL2SRV_TCONST``, the vehicle's
  parameter), else 0;
- ``turn_gain``: the fitted turn gain (1 until the turn fit has enough banked samples);
- ``sep_margin_m``: the ``margin_percentile`` percentile of the vehicle's one-decision position
  prediction errors (the first step of the previous decision's predicted path, against the
  position the next decision starts from) over the last ``margin_window`` decisions, times
  ``margin_scale``; 0 until ``min_margin_samples`` errors were measured.

Obstacle rows (vehicles the ground station does not command) are left as they are.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_planner.contract import Decision, UavObs
from gcs_planner.fleet.roll_model import RollIdConfig, RollModel, RollModelEstimator
from gcs_planner.planning.fleet_state import is_obstacle

__all__ = ["RollTrackConfig", "RollTracker", "VehicleRollTracker"]


@dataclass(frozen=True)
class RollTrackConfig:
    """Settings of the online identification (sim seconds, metres).

    Attributes:
        identification: the estimator's settings.
        refit_every_s: refit a vehicle's model at most this often.
        min_fit_samples: a roll fit is trusted from this many grid samples on.
        margin_percentile: percentile of the one-decision prediction errors taken as the margin.
        margin_window: prediction errors kept per vehicle (decisions).
        min_margin_samples: the margin is 0 until this many errors were measured.
        margin_scale: the margin is the percentile times this.
        max_margin_m: the margin never exceeds this (a glitch must not push the fleet apart).
        fly_fit: give the planner the fitted lag and turn gain (False: the advertised model
            only, with the measured margin; an ablation, docs/results/roll-model.md).
    """

    identification: RollIdConfig = field(default_factory=RollIdConfig)
    refit_every_s: float = 5.0
    min_fit_samples: int = 200
    margin_percentile: float = 90.0
    margin_window: int = 60
    min_margin_samples: int = 5
    margin_scale: float = 1.0
    max_margin_m: float = 60.0
    fly_fit: bool = True

    def __post_init__(self) -> None:
        if not (0.0 <= self.margin_percentile <= 100.0 and self.margin_scale >= 0.0 and self.max_margin_m >= 0.0):
            raise ValueError("RollTrackConfig: margin_percentile in [0, 100], margin_scale and max_margin_m >= 0")
        if self.margin_window < 1 or self.min_margin_samples < 1 or self.min_fit_samples < 1:
            raise ValueError("RollTrackConfig: margin_window, min_margin_samples, min_fit_samples must be >= 1")


class VehicleRollTracker:
    """One vehicle: its estimator, its prediction errors and the fields the planner gets.

    Args:
        sysid: the vehicle.
        advertised_tau_s: its advertised roll time constant (RLL2SRV_TCONST), None if unknown.
        config: the settings.
    """

    def __init__(self, sysid: int, advertised_tau_s: float | None, config: RollTrackConfig) -> None:
        self.sysid = sysid
        self.cfg = config
        self.advertised_tau_s = advertised_tau_s
        self.estimator = RollModelEstimator(config.identification)
        self.errors: deque[float] = deque(maxlen=config.margin_window)
        self._pending: tuple[float, float, float] | None = None  # (t, east, north) predicted
        self._last_fit_t = -math.inf
        self.fits = 0

    @property
    def model(self) -> RollModel | None:
        """The latest fit if it is trustworthy (enough samples), else None."""
        m = self.estimator.model
        return m if m is not None and m.samples >= self.cfg.min_fit_samples else None

    @property
    def margin_m(self) -> float:
        """The separation margin now (module docstring)."""
        if len(self.errors) < self.cfg.min_margin_samples:
            return 0.0
        p = float(np.percentile(np.asarray(self.errors), self.cfg.margin_percentile))
        return min(self.cfg.max_margin_m, self.cfg.margin_scale * p)

    def due_s(self, t_s: float) -> float:
        """Sim seconds this vehicle's refit is overdue at ``t_s`` (>= 0: due; a restarted clock is due)."""
        if t_s < self._last_fit_t:
            return math.inf
        return t_s - self._last_fit_t - self.cfg.refit_every_s

    def refit(self, t_s: float) -> None:
        """Refit the roll model now."""
        self._last_fit_t = t_s
        self.estimator.fit()
        self.fits += 1

    def check_prediction(self, t_s: float, east: float, north: float, tol_s: float) -> None:
        """Measure the pending prediction against the position at ``t_s`` (if it was for then)."""
        if self._pending is not None:
            tp, pe, pn = self._pending
            if abs(tp - t_s) <= tol_s and all(math.isfinite(v) for v in (pe, pn, east, north)):
                self.errors.append(math.hypot(pe - east, pn - north))
        self._pending = None

    def predict(self, t_s: float, east: float, north: float) -> None:
        """The position the current decision predicts for sim time ``t_s``."""
        self._pending = (t_s, east, north)

    def fields(self) -> tuple[float, float, float]:
        """(roll_lag_s, turn_gain, sep_margin_m) for the vehicle's UavObs."""
        m = self.model if self.cfg.fly_fit else None
        lag = m.lag_s if m is not None else (self.advertised_tau_s or 0.0)
        gain = m.turn_gain if m is not None else 1.0
        return float(lag), float(gain), self.margin_m

    def as_dict(self) -> dict[str, Any]:
        """The summary's / MQTT's ``roll_model`` entry of this vehicle."""
        lag, gain, margin = self.fields()
        fit = self.estimator.model
        flown = self.model is not None and self.cfg.fly_fit
        out: dict[str, Any] = {"source": "fit" if flown else "advertised",
                               "lag_s": round(lag, 3), "turn_gain": round(gain, 4),
                               "sep_margin_m": round(margin, 2), "prediction_errors": len(self.errors)}
        if fit is not None:
            out.update({"delay_s": round(fit.delay_s, 3), "tau_s": round(fit.tau_s, 3),
                        "rms_deg": round(fit.rms_deg, 3), "samples": fit.samples})
        if self.errors:
            out["prediction_error_p90_m"] = round(float(np.percentile(np.asarray(self.errors), 90.0)), 2)
        return out


class RollTracker:
    """The fleet's roll models and margins (module docstring).

    Args:
        config: the settings.
        sample_time_s: the decision period (a prediction is checked at the next decision).
    """

    def __init__(self, config: RollTrackConfig | None = None, sample_time_s: float = 1.0) -> None:
        self.cfg = config or RollTrackConfig()
        self.sample_time_s = float(sample_time_s)
        self.vehicles: dict[int, VehicleRollTracker] = {}

    def vehicle(self, sysid: int, advertised_tau_s: float | None = None) -> VehicleRollTracker:
        """The tracker of ``sysid`` (created on first use; the advertised tau kept up to date)."""
        v = self.vehicles.get(sysid)
        if v is None:
            v = self.vehicles[sysid] = VehicleRollTracker(sysid, advertised_tau_s, self.cfg)
        elif advertised_tau_s is not None:
            v.advertised_tau_s = advertised_tau_s
        return v

    def add_command(self, sysid: int, t_s: float, roll_rad: float) -> None:
        """A roll setpoint sent to ``sysid`` at sim time ``t_s``."""
        self.vehicle(sysid).estimator.add_command(t_s, roll_rad)

    def add_attitude(self, sysid: int, t_s: float, roll_rad: float, yaw_rad: float, airspeed_mps: float) -> None:
        """An ATTITUDE report of ``sysid`` (with the airspeed the planner flies it at)."""
        self.vehicle(sysid).estimator.add_attitude(t_s, roll_rad, yaw_rad, airspeed_mps)

    def apply(self, t_s: float, uavs: Sequence[UavObs]) -> list[UavObs]:
        """Check the last predictions, refit, and return ``uavs`` with the fields filled in.

        At most one vehicle is refitted per call (the most overdue one; a fit takes ~15 ms), so
        a decision never waits for the whole fleet's fits.
        """
        mine = [self.vehicles[u.sysid] for u in uavs if u.sysid in self.vehicles and not is_obstacle(u)]
        due = [v for v in mine if v.due_s(t_s) >= 0.0]
        if due:
            max(due, key=lambda v: v.due_s(t_s)).refit(t_s)
        out: list[UavObs] = []
        for u in uavs:
            v = self.vehicles.get(u.sysid)
            if v is None or is_obstacle(u):
                out.append(u)
                continue
            v.check_prediction(t_s, u.east, u.north, 0.25 * self.sample_time_s)
            lag, gain, margin = v.fields()
            out.append(dataclasses.replace(u, roll_lag_s=lag, turn_gain=gain, sep_margin_m=margin))
        return out

    def on_decision(self, decision: Decision) -> None:
        """Keep the decision's one-step predictions (first point of each predicted path)."""
        paths = np.asarray(decision.predicted_paths, dtype=float)
        if paths.ndim != 3 or paths.shape[0] != len(decision.sysids) or paths.shape[1] < 1:
            return
        t_next = float(decision.t_s) + self.sample_time_s
        for i, sysid in enumerate(decision.sysids):
            v = self.vehicles.get(int(sysid))
            if v is not None:
                v.predict(t_next, float(paths[i, 0, 0]), float(paths[i, 0, 1]))

    def summary(self) -> dict[str, dict[str, Any]]:
        """``{sysid (str): roll_model entry}`` of every vehicle (for the summary, MQTT, Rerun)."""
        return {str(s): v.as_dict() for s, v in sorted(self.vehicles.items())}
