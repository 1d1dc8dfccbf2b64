"""The online roll-response fit recovers the response a vehicle really flies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_planner.fleet.roll_model import RollIdConfig, RollModelEstimator
from uavworld.angles import wrap_pi
from uavworld.dynamics import GRAVITY_MPS2, roll_autopilot_step

AIRSPEED = 30.0


def _fly(*, tau: float, lag: float = 0.0, delay: float = 0.0, turn_gain: float = 1.0, seconds: float = 60.0,
         hold: bool = False, seed: int = 0) -> RollModelEstimator:
    """Roll commands every second (10 Hz setpoints), the response of a vehicle with a delay, a
    hidden first-order lag (cotrack's ``--roll-lag``) and its roll loop, reported at 10 Hz."""
    rng = np.random.default_rng(seed)
    est = RollModelEstimator()
    dt = 0.02
    phi = lagged = yaw = t = 0.0
    cmd = math.radians(20.0)
    sent: list[float] = []
    for k in range(int(seconds / dt)):
        if k % 50 == 0 and not hold:
            cmd = math.radians(float(rng.uniform(-40.0, 40.0)))
        if k % 5 == 0:
            est.add_command(t, cmd)
        sent.append(cmd)
        u = sent[max(0, len(sent) - 1 - int(round(delay / dt)))]
        if lag > 0:
            lagged = u + (lagged - u) * math.exp(-dt / lag)
            u = lagged
        phi = float(roll_autopilot_step(phi, u, dt, tau, math.radians(90.0), math.radians(45.0)))
        yaw += turn_gain * GRAVITY_MPS2 * math.tan(phi) / AIRSPEED * dt
        t += dt
        if k % 5 == 0:
            est.add_attitude(t, phi, float(wrap_pi(yaw)), AIRSPEED)
    return est


@pytest.mark.parametrize(("lag", "delay"), [(0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (0.0, 0.3)])
def test_the_equivalent_lag_is_found(lag: float, delay: float) -> None:
    model = _fly(tau=0.25, lag=lag, delay=delay).fit()
    assert model is not None
    # the roll loop's 90 deg/s rate limit on 80 deg steps reads as ~0.08 s more lag
    assert model.lag_s == pytest.approx(0.25 + lag + delay, abs=0.15)
    assert model.rms_deg < 3.0
    assert model.turn_gain == pytest.approx(1.0, abs=0.02)


def test_a_slow_turning_airframe_is_seen() -> None:
    model = _fly(tau=0.11, delay=0.1, turn_gain=0.74).fit()
    assert model is not None and model.turn_gain == pytest.approx(0.74, abs=0.02)


def test_no_fit_from_a_command_that_never_moves() -> None:
    est = _fly(tau=0.25, hold=True)
    assert est.fit() is None


def test_a_restarted_clock_starts_the_window_over() -> None:
    est = _fly(tau=0.25, seconds=20.0)
    before = est.fit()
    assert before is not None
    est.add_command(1.0, 0.1)  # the vehicle's clock went back to 1 s: a restart
    est.add_attitude(1.0, 0.0, 0.0, AIRSPEED)
    assert len(est._att) == 1 and len(est._cmd) == 1  # the old samples are gone
    assert est.fit() == before  # one sample fits nothing: the last model stands


def test_a_clock_stepping_back_a_little_keeps_the_history() -> None:
    """The ground station's extrapolated clock steps back a few ms when a report corrects it
    (free-running autopilots under load): the setpoint replaces the last one, nothing is lost."""
    est = _fly(tau=0.25, seconds=20.0)
    n, (t_last, _) = len(est._cmd), est._cmd[-1]
    est.add_command(t_last - 0.004, 0.3)
    assert len(est._cmd) == n and est._cmd[-1] == (t_last, 0.3)
    est.add_command(t_last + 0.1, -0.2)
    assert len(est._cmd) == n + 1 and [t for t, _ in est._cmd] == sorted(t for t, _ in est._cmd)


def test_bad_reports_are_ignored() -> None:
    est = RollModelEstimator()
    est.add_attitude(1.0, math.nan, 0.0, AIRSPEED)
    est.add_attitude(1.0, 0.0, 0.0, 0.0)
    est.add_command(math.inf, 0.0)
    assert not est._att and not est._cmd


def test_config_is_checked() -> None:
    with pytest.raises(ValueError, match="bracket 1"):
        RollIdConfig(turn_gain_bounds=(1.1, 2.0))
    with pytest.raises(ValueError, match="taus_s"):
        RollIdConfig(taus_s=())
