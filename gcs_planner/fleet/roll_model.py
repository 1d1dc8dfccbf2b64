"""The roll response a vehicle really flies, identified online from what was commanded and flown.

[ours] The paper's planner, and cotrack's until this module, assumes the model it was given: a
roll command is flown at once (the cost's zero-order-hold Dubins arcs) or through the vehicle's
advertised first-order loop (``RLL2SRV_TCONST``), and the heading turns at ``g tan(roll) / v``.
A real autopilot parts from that: ArduPlane's roll follows a GUIDED roll demand a quarter of a
second late, and its SITL airframe turns at about three quarters of the coordinated-turn rate
(docs/ardupilot.md). A ground station that flies a model that is not the vehicle's misjudges
where its aircraft will be, which is what separation depends on.

:class:`RollModelEstimator` keeps a sliding window of the roll setpoints the ground station sent
(sim time, radians; a setpoint holds until the next one, as ArduPlane and cotrack's simulator
hold it) and of the vehicle's reports (``ATTITUDE``: roll, heading; its airspeed), and fits:

- **roll**: ``phi' = (u(t - delay) - phi) / tau``, a pure delay and a first-order lag, by grid
  search over (delay, tau) minimising the rms error of the simulated roll against the reported
  one on a uniform grid (the first-order recursion is exact for a command held over each grid
  step; one numpy recursion runs it for every delay and time constant at once: the full grid,
  ~13 ms for a 30 s window on the 2-core machine of docs/results/roll-model.md). The fit needs the command to move: below
  ``min_command_std_deg`` over the window it is not updated (a vehicle holding one roll says
  nothing about its response);
- **turn**: the heading rate against the coordinated-turn rate of the reported roll,
  ``psi' = turn_gain * g tan(phi) / v`` with ``v`` the airspeed the planner flies the vehicle at,
  a least-squares slope over the samples banked more than ``min_bank_deg`` (``turn_gain`` 1 is
  the paper's model). The heading rate is the difference of consecutive reported headings (the
  body yaw rate of ``ATTITUDE`` is the heading rate times cos(roll) in a level turn).

:attr:`RollModel.lag_s` = delay + tau is the pure delay that a first-order lag amounts to for
commands that change slowly against tau; the planner's roll-outs use it (a held command takes
effect ``lag_s`` after it was sent). Pure numpy/scipy: no clock, no I/O.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from uavworld.angles import wrap_pi
from uavworld.arrays import F64
from uavworld.dynamics import GRAVITY_MPS2

__all__ = ["RollIdConfig", "RollModel", "RollModelEstimator"]


@dataclass(frozen=True)
class RollModel:
    """One vehicle's identified roll and turn response.

    Attributes:
        delay_s: pure delay of the roll behind the command, seconds.
        tau_s: first-order time constant after the delay, seconds.
        turn_gain: heading rate over the coordinated-turn rate ``g tan(roll) / v`` (1: the model).
        rms_deg: rms error of the fitted roll against the reported one, degrees.
        samples: reported samples the fit used.
    """

    delay_s: float
    tau_s: float
    turn_gain: float
    rms_deg: float
    samples: int

    @property
    def lag_s(self) -> float:
        """The equivalent pure lag delay + tau, seconds (what the planner's roll-outs delay by)."""
        return self.delay_s + self.tau_s

    def as_dict(self) -> dict[str, float | int]:
        """The fit for the summary, MQTT and Rerun (seconds, degrees, a plain number)."""
        return {"delay_s": round(self.delay_s, 3), "tau_s": round(self.tau_s, 3),
                "lag_s": round(self.lag_s, 3), "turn_gain": round(self.turn_gain, 4),
                "rms_deg": round(self.rms_deg, 3), "samples": self.samples}


@dataclass(frozen=True)
class RollIdConfig:
    """Settings of the identification (sim seconds, degrees).

    Attributes:
        window_s: length of the sliding window fitted.
        grid_dt_s: resampling step of the fit.
        max_delay_s, delay_step_s: the delays tried, 0 .. max in steps.
        taus_s: the time constants tried.
        min_command_std_deg: the roll fit waits for this much movement of the command.
        min_bank_deg: samples banked less than this are left out of the turn fit.
        min_turn_samples: the turn fit waits for this many banked samples.
        turn_gain_bounds: the turn gain is clipped to this range (a bad fit never flies).
    """

    window_s: float = 30.0
    grid_dt_s: float = 0.05
    max_delay_s: float = 2.0
    delay_step_s: float = 0.05
    taus_s: tuple[float, ...] = tuple(float(x) for x in np.round(np.geomspace(0.02, 2.0, 24), 4))
    min_command_std_deg: float = 3.0
    min_bank_deg: float = 5.0
    min_turn_samples: int = 20
    turn_gain_bounds: tuple[float, float] = (0.3, 1.5)

    def __post_init__(self) -> None:
        if not (self.window_s > 0 and self.grid_dt_s > 0 and self.delay_step_s > 0 and self.max_delay_s >= 0):
            raise ValueError("RollIdConfig: window_s, grid_dt_s, delay_step_s must be > 0, max_delay_s >= 0")
        if not self.taus_s or min(self.taus_s) <= 0:
            raise ValueError("RollIdConfig.taus_s must hold time constants > 0")
        lo, hi = self.turn_gain_bounds
        if not 0 < lo <= 1.0 <= hi:
            raise ValueError("RollIdConfig.turn_gain_bounds must bracket 1")


def _lag_responses(a: F64, U: F64, y0: float) -> F64:
    """(T, D, K) first-order lag responses: ``y[k] = a y[k-1] + (1 - a) u[k-1]``, ``y[0] = y0``.

    One row per pole ``a`` (T,) and command row of ``U`` (D, K): the exact response of the lag
    to ``u`` held over each grid step, the recursion over the K steps with every pole and row
    at once (what ``scipy.signal.lfilter([0, 1 - a], [1, -a], U, zi=y0)`` computes, term for
    term, without importing scipy.signal, ~0.6 s at the ground station's start).
    """
    aa = a[:, None]
    gain = (1.0 - a)[:, None]
    Y = np.empty((a.size, *U.shape))
    y = np.full((a.size, U.shape[0]), y0)
    Y[:, :, 0] = y
    for k in range(1, U.shape[1]):
        y = gain * U[None, :, k - 1] + aa * y
        Y[:, :, k] = y
    return Y


class RollModelEstimator:
    """Sliding-window identification of one vehicle's roll and turn response (module docstring).

    Args:
        config: the identification settings.
    """

    def __init__(self, config: RollIdConfig | None = None) -> None:
        self.cfg = config or RollIdConfig()
        self._cmd: deque[tuple[float, float]] = deque()
        self._att: deque[tuple[float, float, float, float]] = deque()
        self.model: RollModel | None = None
        self._roll_fit: tuple[float, float, float, int] | None = None
        self._turn_gain = 1.0

    def add_command(self, t_s: float, roll_rad: float) -> None:
        """A roll setpoint sent at sim time ``t_s`` (held until the next one).

        A time more than 1 s before the last one is a restarted clock: the history starts over.
        A time at (or a little before) the last one replaces the last setpoint at the last one's
        time, so the history stays ordered. Equal times are the ground station's clock held
        while a late report catches up (:mod:`gcs_planner.fleet.vehicle_clock`); a time a little
        before is defence: the clock no longer steps back (it did, up to 0.7 s under load, and
        clearing the history at each step kept two of three ArduPlane fits below the trusted
        sample count for a whole run).
        """
        if math.isfinite(t_s) and math.isfinite(roll_rad):
            if self._cmd and t_s < self._cmd[-1][0] - 1.0:
                self._cmd.clear()  # a restarted clock: start over
            elif self._cmd and t_s <= self._cmd[-1][0]:
                self._cmd[-1] = (self._cmd[-1][0], float(roll_rad))
                return
            self._cmd.append((float(t_s), float(roll_rad)))

    def add_attitude(self, t_s: float, roll_rad: float, yaw_rad: float, airspeed_mps: float) -> None:
        """A reported attitude at sim time ``t_s`` (roll and heading, rad; the planner's airspeed)."""
        if not all(math.isfinite(v) for v in (t_s, roll_rad, yaw_rad, airspeed_mps)) or airspeed_mps <= 0:
            return
        if self._att and t_s <= self._att[-1][0]:
            if t_s < self._att[-1][0] - 1.0:
                self._att.clear()  # a restarted clock
            else:
                return  # a duplicate or reordered report
        self._att.append((float(t_s), float(roll_rad), float(yaw_rad), float(airspeed_mps)))

    def _trim(self) -> None:
        if not self._att:
            return
        t_end = self._att[-1][0]
        while self._att and self._att[0][0] < t_end - self.cfg.window_s:
            self._att.popleft()
        # keep the commands that can still be in effect at the window's start (a delay back)
        keep_from = t_end - self.cfg.window_s - self.cfg.max_delay_s
        while len(self._cmd) > 1 and self._cmd[1][0] <= keep_from:
            self._cmd.popleft()

    def fit(self) -> RollModel | None:
        """Refit on the current window; the latest model (None until the first roll fit)."""
        self._trim()
        roll = self._fit_roll()
        if roll is not None:
            self._roll_fit = roll
        gain = self._fit_turn()
        if gain is not None:
            self._turn_gain = gain
        if self._roll_fit is None:
            return self.model
        d, tau, rms, n = self._roll_fit
        self.model = RollModel(d, tau, self._turn_gain, rms, n)
        return self.model

    def _fit_roll(self) -> tuple[float, float, float, int] | None:
        cfg = self.cfg
        if len(self._cmd) < 2 or len(self._att) < 10:
            return None
        att = np.array(self._att)
        cmd = np.array(self._cmd)
        t0 = max(float(att[0, 0]), float(cmd[0, 0]) + cfg.max_delay_s)
        t1 = float(att[-1, 0])
        if t1 - t0 < 5.0:
            return None
        grid = np.arange(t0, t1, cfg.grid_dt_s)
        meas = np.interp(grid, att[:, 0], att[:, 1])
        span = np.searchsorted(cmd[:, 0], grid, side="right") - 1
        if math.degrees(float(np.std(cmd[np.clip(span, 0, None), 1]))) < cfg.min_command_std_deg:
            return None  # the command held still: nothing to learn about the response
        # every delay at once: U[i, k] is the command in effect at grid[k] - delays[i] (the last
        # setpoint sent at or before it); then one filter pass per time constant over all delays
        delays = np.arange(0.0, cfg.max_delay_s + 1e-9, cfg.delay_step_s)
        idx = np.searchsorted(cmd[:, 0], grid[None, :] - delays[:, None], side="right") - 1
        U = cmd[np.clip(idx, 0, None), 1]
        poles = np.array([math.exp(-cfg.grid_dt_s / tau) for tau in cfg.taus_s])
        Ys = _lag_responses(poles, U, float(meas[0]))
        best_err, best_d, best_tau = math.inf, 0.0, 0.0
        for j, tau in enumerate(cfg.taus_s):
            err = np.sqrt(np.mean((Ys[j] - meas[None, :]) ** 2, axis=1))
            i = int(np.argmin(err))
            if err[i] < best_err:
                best_err, best_d, best_tau = float(err[i]), float(delays[i]), float(tau)
        return best_d, best_tau, math.degrees(best_err), int(grid.size)

    def _fit_turn(self) -> float | None:
        cfg = self.cfg
        if len(self._att) < cfg.min_turn_samples + 1:
            return None
        att = np.array(self._att)
        dt = np.diff(att[:, 0])
        ok = dt > 1e-6
        rate = np.zeros_like(dt)
        rate[ok] = wrap_pi(np.diff(att[:, 2]))[ok] / dt[ok]
        roll_mid = 0.5 * (att[1:, 1] + att[:-1, 1])
        v = 0.5 * (att[1:, 3] + att[:-1, 3])
        x: F64 = GRAVITY_MPS2 * np.tan(roll_mid) / v
        sel = ok & (np.abs(roll_mid) >= math.radians(cfg.min_bank_deg)) & (dt < 1.0)
        if int(sel.sum()) < cfg.min_turn_samples:
            return None
        k = float(np.dot(rate[sel], x[sel]) / np.dot(x[sel], x[sel]))
        lo, hi = cfg.turn_gain_bounds
        return min(hi, max(lo, k))
