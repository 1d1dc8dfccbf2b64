"""Dubins kinematics and roll autopilot against closed forms and a fine RK4 reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavworld.dynamics import (
    GRAVITY_MPS2,
    STRAIGHT_ROLL_RAD,
    dubins_step,
    roll_autopilot_step,
    turn_radius_m,
    turn_rate_rps,
)

V = 30.0
PHI45 = math.radians(45.0)


def rk4_reference(
    east: float, north: float, yaw: float, rolls: list[float], v: float, dt_s: float,
    wind: tuple[float, float] = (0.0, 0.0), substeps: int = 400,
) -> tuple[float, float, float]:
    """Classic RK4 of e'=v sin(psi)+we, n'=v cos(psi)+wn, psi'=g tan(phi)/v, roll held per dt."""

    def f(state: np.ndarray, phi: float) -> np.ndarray:
        _, _, psi = state
        return np.array([v * math.sin(psi) + wind[0], v * math.cos(psi) + wind[1],
                         GRAVITY_MPS2 * math.tan(phi) / v])

    x = np.array([east, north, yaw], dtype=np.float64)
    h = dt_s / substeps
    for phi in rolls:
        for _ in range(substeps):
            k1 = f(x, phi)
            k2 = f(x + 0.5 * h * k1, phi)
            k3 = f(x + 0.5 * h * k2, phi)
            k4 = f(x + h * k3, phi)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return float(x[0]), float(x[1]), float(x[2])


def ang_diff(a: float, b: float) -> float:
    return (a - b + math.pi) % (2 * math.pi) - math.pi


def test_turn_rate_and_radius_closed_forms() -> None:
    # docs/method.md §6: 30 m/s, 45 deg -> R_min 91.7 m, 0.327 rad/s.
    assert float(turn_rate_rps(PHI45, V)) == pytest.approx(GRAVITY_MPS2 / V, rel=1e-12)
    assert float(turn_rate_rps(PHI45, V)) == pytest.approx(0.327, abs=5e-4)
    assert float(turn_radius_m(PHI45, V)) == pytest.approx(V * V / GRAVITY_MPS2, rel=1e-12)
    assert float(turn_radius_m(PHI45, V)) == pytest.approx(91.7, abs=0.1)  # 91.77 m
    assert float(turn_radius_m(-PHI45, V)) == pytest.approx(float(turn_radius_m(PHI45, V)))
    assert math.isinf(float(turn_radius_m(0.0, V)))
    phi = np.radians([5.0, 20.0, 30.0, -30.0])
    assert np.allclose(turn_rate_rps(phi, V) * turn_radius_m(phi, V), V * np.sign(phi))


@pytest.mark.parametrize("roll_deg", [45.0, -30.0, 10.0])
@pytest.mark.parametrize("dt_s", [0.02, 0.1])
def test_full_circle_constant_roll(roll_deg: float, dt_s: float) -> None:
    """Constant roll flies a circle of radius v^2/(g tan phi) that closes after 2 pi / rate."""
    phi = math.radians(roll_deg)
    rate = GRAVITY_MPS2 * math.tan(phi) / V
    radius = V * V / (GRAVITY_MPS2 * abs(math.tan(phi)))
    period = 2 * math.pi / abs(rate)
    n = int(round(period / dt_s))
    dt = period / n  # a whole number of steps spanning exactly one period
    e0, n0, psi0 = 120.0, -40.0, math.radians(30.0)
    # Right bank (phi > 0) turns clockwise: the centre lies to the right of the heading.
    side = 1.0 if phi > 0 else -1.0
    ce = e0 + side * radius * math.cos(psi0)
    cn = n0 - side * radius * math.sin(psi0)
    e, nn, psi = e0, n0, psi0
    dists = []
    yaws = [psi]
    for _ in range(n):
        e, nn, psi = (float(x) for x in dubins_step(e, nn, psi, phi, V, dt))
        dists.append(math.hypot(e - ce, nn - cn))
        yaws.append(psi)
    assert np.allclose(dists, radius, rtol=0, atol=1e-6)
    assert math.hypot(e - e0, nn - n0) < 1e-6  # the circle closes
    assert abs(ang_diff(psi, psi0)) < 1e-9
    # Yaw changes at exactly the turn rate, in the sign of the roll (clockwise for right bank).
    steps = np.array([ang_diff(b, a) for a, b in zip(yaws[:-1], yaws[1:])])
    assert np.allclose(steps, rate * dt, atol=1e-12)
    assert np.all(np.abs(np.array(yaws)) <= math.pi)  # wrapped to [-pi, pi)


def test_right_bank_turns_clockwise_from_north() -> None:
    """Heading north with right bank: the vehicle moves north then curves east (yaw grows)."""
    e, n, psi = dubins_step(0.0, 0.0, 0.0, math.radians(30.0), V, 1.0)
    assert float(n) > 0 and float(e) > 0 and float(psi) > 0


def test_exact_zoh_matches_fine_rk4_over_piecewise_constant_rolls() -> None:
    rng = np.random.default_rng(11)
    rolls = list(rng.uniform(-PHI45, PHI45, size=10))
    state = (10.0, 20.0, 1.0)
    e, n, psi = state
    for phi in rolls:  # one exact step per 1 s hold, as the planner uses it
        e, n, psi = (float(x) for x in dubins_step(e, n, psi, phi, V, 1.0))
    re, rn, rpsi = rk4_reference(*state, rolls, V, 1.0)
    assert math.hypot(e - re, n - rn) < 1e-7
    assert abs(ang_diff(psi, rpsi)) < 1e-10


def test_exact_zoh_with_wind_matches_rk4() -> None:
    wind = (4.0, -3.0)
    rolls = [0.3, -0.5, 0.0, 0.7]
    e, n, psi = 0.0, 0.0, -2.0
    for phi in rolls:
        e, n, psi = (float(x) for x in dubins_step(e, n, psi, phi, V, 1.0, *wind))
    re, rn, _ = rk4_reference(0.0, 0.0, -2.0, rolls, V, 1.0, wind=wind)
    assert math.hypot(e - re, n - rn) < 1e-7


def test_straight_branch_at_zero_roll() -> None:
    psi = math.radians(60.0)
    e, n, p = dubins_step(5.0, 7.0, psi, 0.0, V, 2.0)
    assert float(e) == pytest.approx(5.0 + 2.0 * V * math.sin(psi), abs=1e-12)
    assert float(n) == pytest.approx(7.0 + 2.0 * V * math.cos(psi), abs=1e-12)
    assert float(p) == pytest.approx(psi, abs=1e-15)


@pytest.mark.parametrize("dt_s", [0.02, 1.0, 5.0])
def test_tiny_roll_is_continuous_across_the_straight_threshold(dt_s: float) -> None:
    psi = 0.7
    below = dubins_step(0.0, 0.0, psi, 0.999 * STRAIGHT_ROLL_RAD, V, dt_s)  # straight branch
    above = dubins_step(0.0, 0.0, psi, 1.001 * STRAIGHT_ROLL_RAD, V, dt_s)  # arc branch
    zero = dubins_step(0.0, 0.0, psi, 0.0, V, dt_s)
    # Ignoring a turn of rate w for dt moves the vehicle by at most v*w*dt^2/2 sideways.
    bound = GRAVITY_MPS2 * math.tan(1.001 * STRAIGHT_ROLL_RAD) * dt_s**2 / 2 * 1.01 + 1e-9
    for a, b, c in zip(below[:2], above[:2], zero[:2]):
        assert abs(float(a) - float(b)) < bound
        assert abs(float(a) - float(c)) < bound
    assert abs(float(below[2]) - float(above[2])) < 1e-8
    # Small but clearly turning rolls lose no accuracy to cancellation in the arc formula.
    for phi in (1e-5, 1e-4):
        got = dubins_step(0.0, 0.0, psi, phi, V, dt_s)
        ref = rk4_reference(0.0, 0.0, psi, [phi], V, dt_s, substeps=50)
        assert math.hypot(float(got[0]) - ref[0], float(got[1]) - ref[1]) < 1e-6


def test_wind_drift_over_a_full_circle() -> None:
    """In steady wind the closed air-relative circle drifts by exactly wind * period."""
    phi = PHI45
    rate = GRAVITY_MPS2 * math.tan(phi) / V
    period = 2 * math.pi / rate
    n = 500
    dt = period / n
    we, wn = 3.0, -2.0
    e, nn, psi = 0.0, 0.0, 0.4
    for _ in range(n):
        e, nn, psi = (float(x) for x in dubins_step(e, nn, psi, phi, V, dt, we, wn))
    assert e == pytest.approx(we * period, abs=1e-6)
    assert nn == pytest.approx(wn * period, abs=1e-6)
    # Straight flight: ground displacement = (air velocity + wind) * dt.
    e, nn, _ = dubins_step(0.0, 0.0, 0.0, 0.0, V, 2.0, we, wn)
    assert (float(e), float(nn)) == pytest.approx((2 * we, 2 * (V + wn)))


def test_broadcasting_over_population_shapes_equals_a_loop() -> None:
    rng = np.random.default_rng(3)
    shape = (4, 3, 5)  # e.g. population x UAVs x horizon
    e = rng.uniform(-500, 500, shape)
    n = rng.uniform(-500, 500, shape)
    psi = rng.uniform(-math.pi, math.pi, shape)
    phi = rng.uniform(-PHI45, PHI45, shape)
    phi[0, 0, :] = 0.0  # mix straight and turning branches in one call
    v = rng.uniform(20, 35, (3, 1))  # per-UAV airspeed, broadcast
    E, N, P = dubins_step(e, n, psi, phi, v, 0.5, 1.0, 2.0)
    assert E.shape == N.shape == P.shape == shape
    for idx in np.ndindex(shape):
        one = dubins_step(e[idx], n[idx], psi[idx], phi[idx], v[idx[1], 0], 0.5, 1.0, 2.0)
        assert (float(E[idx]), float(N[idx]), float(P[idx])) == pytest.approx(
            tuple(float(x) for x in one), abs=1e-12)
    R = roll_autopilot_step(phi, -phi, 0.02, 0.25, np.radians(90.0), np.full((3, 1), PHI45))
    assert R.shape == shape


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    psi=st.floats(-math.pi, math.pi),
    phi=st.floats(-PHI45, PHI45),
    dt1=st.floats(0.01, 3.0),
    dt2=st.floats(0.01, 3.0),
)
def test_exact_integration_composes(psi: float, phi: float, dt1: float, dt2: float) -> None:
    """Exact ZOH is a flow: two steps of dt1 and dt2 equal one step of dt1 + dt2."""
    a = dubins_step(0.0, 0.0, psi, phi, V, dt1)
    b = dubins_step(*a, phi, V, dt2)
    c = dubins_step(0.0, 0.0, psi, phi, V, dt1 + dt2)
    tol = 1e-8
    if abs(phi) < STRAIGHT_ROLL_RAD:  # straight-branch approximation: ignores a sideways v*w*t^2/2
        tol += GRAVITY_MPS2 * math.tan(abs(phi)) * (dt1 + dt2) ** 2 / 2
    else:  # round-off of v/w * (sin(psi1) - sin(psi0)) grows like eps * v / w at tiny turn rates
        tol += 8 * np.finfo(float).eps * V / abs(GRAVITY_MPS2 * math.tan(phi) / V)
    assert math.hypot(float(b[0]) - float(c[0]), float(b[1]) - float(c[1])) < tol
    assert abs(ang_diff(float(b[2]), float(c[2]))) < 1e-10
    # Chord never longer than the arc flown.
    assert math.hypot(float(c[0]), float(c[1])) <= V * (dt1 + dt2) + tol


# ------------------------------------------------------------------ roll autopilot

TAU = 0.25
RATE = math.radians(90.0)


def run_autopilot(roll0: float, cmd: float, dt: float, n: int, tau: float = TAU,
                  rate: float = RATE, lim: float = PHI45) -> np.ndarray:
    out = [roll0]
    r = roll0
    for _ in range(n):
        r = float(roll_autopilot_step(r, cmd, dt, tau, rate, lim))
        out.append(r)
    return np.array(out)


def test_first_order_response_63_percent_after_tau() -> None:
    cmd = math.radians(5.0)  # initial demanded rate 20 deg/s < 90 deg/s: not rate limited
    traj = run_autopilot(0.0, cmd, TAU / 25, 25)
    assert traj[-1] / cmd == pytest.approx(1 - math.exp(-1), abs=1e-9)
    # And the whole trajectory is the exponential, independent of the step size.
    t = np.arange(26) * TAU / 25
    assert np.allclose(traj, cmd * (1 - np.exp(-t / TAU)), atol=1e-12)
    coarse = run_autopilot(0.0, cmd, TAU / 5, 5)
    assert coarse[-1] == pytest.approx(traj[-1], abs=1e-12)


def test_rate_limit_respected() -> None:
    dt = 0.02
    traj = run_autopilot(math.radians(-40.0), PHI45, dt, 200)
    steps = np.diff(traj)
    assert np.all(np.abs(steps) <= RATE * dt + 1e-12)
    # A large command is slew-limited at exactly the rate at first.
    assert steps[0] == pytest.approx(RATE * dt, rel=1e-12)
    assert traj[-1] == pytest.approx(PHI45, abs=1e-6)


def test_roll_clamped_to_limit() -> None:
    traj = run_autopilot(0.0, math.radians(80.0), 0.02, 300)
    assert np.all(traj <= PHI45 + 1e-15)
    assert traj[-1] == pytest.approx(PHI45, abs=1e-9)
    traj = run_autopilot(0.0, -math.radians(80.0), 0.02, 300)
    assert np.all(traj >= -PHI45 - 1e-15)
    # A roll outside a (just lowered) limit is brought back inside at once.
    lowered = math.radians(20.0)
    r = float(roll_autopilot_step(PHI45, PHI45, 0.02, TAU, RATE, lowered))
    assert r == pytest.approx(lowered)
