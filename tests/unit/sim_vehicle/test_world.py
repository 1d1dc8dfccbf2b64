"""The shared World: determinism, detections, physics wiring, and the truth log."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from sim_vehicle.scenario import load_scenario
from sim_vehicle.truth_log import TruthLogWriter, truth_log_header
from sim_vehicle.world import World
from tests.helpers.determinism import assert_identical, check_seed_determinism
from uavworld.dynamics import GRAVITY_MPS2
from uavworld.visibility import visible

SC = load_scenario("urban1")


def roll_program(t: float) -> np.ndarray:
    """A fixed roll command schedule for three UAVs (rad)."""
    return np.radians([30.0 * math.sin(0.1 * t), -25.0, 40.0 * math.cos(0.05 * t)])


def run(seed: int, duration_s: float = 60.0) -> dict[str, list]:
    w = World(SC, seed=seed)
    out: dict[str, list] = {"pos": [], "yaw": [], "roll": [], "tgt": [], "det": []}
    for k in range(int(duration_s)):
        w.set_roll_commands(roll_program(float(k)))
        w.step(1.0)
        out["pos"].append(w.positions.copy())
        out["yaw"].append(w.yaw.copy())
        out["roll"].append(w.roll.copy())
        out["tgt"].append(w.target_state()[0].copy())
        out["det"].append([(d.uav_index, d.t_s, *d.position, *d.velocity) for d in w.detections()])
    return out


def test_same_seed_same_run_different_seed_different_target() -> None:
    runs = check_seed_determinism(run, 4, other_seed=5, differ_key=lambda r: r["tgt"], not_even_close=True)
    a, c = runs.same[0], runs.other
    assert sum(len(d) for d in a["det"]) > 0  # detections happened and were compared
    # The fleet's kinematics don't depend on the seed; the target route and the noise do.
    assert_identical(a["pos"], c["pos"], what="seed 5's fleet positions")


def test_sim_clock_and_measured_turn_rate() -> None:
    w = World(SC, seed=0)
    assert w.dt_phys == pytest.approx(1.0 / SC.timing.physics_rate_hz)
    w.set_roll_command(0, math.radians(30.0))
    w.set_roll_command(1, math.radians(89.0))  # clamped to the 45 deg roll limit
    w.step(5.0)  # let the roll settle (tau 0.25 s)
    assert w.t_s == pytest.approx(5.0)
    assert math.degrees(w.roll[0]) == pytest.approx(30.0, abs=1e-6)
    assert math.degrees(w.roll[1]) == pytest.approx(45.0, abs=1e-6)
    assert w.roll[2] == 0.0
    yaw0 = w.yaw.copy()
    w.step(2.0)
    dyaw = (w.yaw - yaw0 + math.pi) % (2 * math.pi) - math.pi
    expect = GRAVITY_MPS2 * np.tan(w.roll) / w.airspeed
    assert np.allclose(dyaw / 2.0, expect, atol=1e-9)
    assert np.allclose(w.yaw_rate, expect, atol=1e-9)
    assert np.allclose(np.linalg.norm(w.ground_velocity, axis=1), SC.vehicle.airspeed_mps)
    assert np.all(w.positions[:, 2] == SC.vehicle.altitude_m)


def test_starts_from_the_scenario_and_larger_fleets() -> None:
    w = World(SC, seed=0)
    assert w.n == 3
    for i, u in enumerate(SC.uavs):
        assert (w.east[i], w.north[i]) == (u.x, u.y)
        assert math.degrees(w.yaw[i]) % 360 == pytest.approx(u.heading_deg % 360)
    big = World(SC, seed=0, n_uavs=10)
    assert big.positions.shape == (10, 3)
    assert len({(round(x), round(y)) for x, y in zip(big.east, big.north)}) == 10  # distinct starts
    with pytest.raises(ValueError):
        World(SC, seed=0, n_uavs=0)
    with pytest.raises(ValueError, match="non-negative"):
        World(SC, seed=-1)
    assert World(SC, seed=np.int64(3)).seed == 3


def place_over_target(w: World, i: int, offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    tgt, _ = w.target_state()
    w.east[i] = tgt[0] + offset[0]
    w.north[i] = tgt[1] + offset[1]
    return tgt


def test_detection_noise_statistics() -> None:
    w = World(SC, seed=9)
    tgt = place_over_target(w, 0)
    w.east[1:] = -5000.0  # the others far away: never see it
    n = 3000
    errs = []
    for _ in range(n):
        dets = w.detections()
        assert [d.uav_index for d in dets] == [0]
        errs.append(dets[0].position - tgt)
    e = np.array(errs)
    sigma = SC.sensor.noise_std_m
    assert np.all(np.abs(e.mean(axis=0)) < 4 * sigma / math.sqrt(n))
    assert np.allclose(e.std(axis=0), sigma, rtol=0.06)
    assert abs(np.corrcoef(e.T)[0, 1]) < 0.1  # independent per axis
    d = w.detections()[0]
    assert d.h_acc_m == sigma
    assert d.distance_m == pytest.approx(SC.vehicle.altitude_m)  # straight above
    assert d.t_s == w.t_s


def test_detections_only_from_uavs_that_see_the_target() -> None:
    w = World(SC, seed=2)
    seen = 0
    unseen = 0
    for k in range(120):
        w.set_roll_commands(roll_program(float(k)))
        w.step(1.0)
        if k % 3 == 0:  # now and then park UAV 2 right above the target, UAV 1 far off
            place_over_target(w, 2, (20.0, -10.0))
            w.east[1] = w.east[1] + 3000.0
        mask = w.visibility()
        tgt, _ = w.target_state()
        ref = np.array([bool(visible(w.positions[i], tgt, SC.buildings, SC.sensor.tan_fov)) for i in range(3)])
        assert np.array_equal(mask, ref)
        got = sorted(d.uav_index for d in w.detections())
        assert got == list(np.nonzero(mask)[0])
        seen += int(mask.sum())
        unseen += int((~mask).sum())
    assert seen > 10 and unseen > 10


def test_per_vehicle_fov_parameter() -> None:
    w = World(SC, seed=0)
    place_over_target(w, 0, (150.0, 0.0))
    place_over_target(w, 1, (150.0, 0.0))
    w.east[2] = -5000.0
    w.tan_fov[1] = math.tan(math.radians(30.0))  # 115 m footprint: 150 m is outside
    mask = w.visibility()
    assert not mask[1]
    # With nothing in the way UAV 0 (45 deg, 200 m footprint) sees it.
    tgt, _ = w.target_state()
    assert mask[0] == bool(visible(w.positions[0], tgt, SC.buildings, SC.sensor.tan_fov))


def test_truth_log_header_rows_and_flush_per_row(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "truth.csv"
    w = World(SC, seed=1)
    header = truth_log_header(3)
    assert header[:4] == ["t", "target_x", "target_y", "visible"]
    assert header[4:16] == [f"uav{i}_{c}" for i in (1, 2, 3) for c in ("x", "y", "z", "roll_deg")]
    writer = TruthLogWriter(path, 3)
    try:
        with open(path, newline="", encoding="utf-8") as fh:  # read while the writer is open
            assert next(csv.reader(fh)) == header
        for k in range(5):
            w.set_roll_commands(roll_program(float(k)))
            w.step(1.0)
            if k == 2:
                place_over_target(w, 0)
            vis_flag = writer.write(w)
            with open(path, newline="", encoding="utf-8") as fh:
                rows = list(csv.DictReader(fh))
            assert len(rows) == k + 1 == writer.rows
            row = rows[-1]
            tgt, _ = w.target_state()
            assert float(row["t"]) == pytest.approx(w.t_s)
            assert (float(row["target_x"]), float(row["target_y"])) == pytest.approx(tuple(tgt), abs=1e-3)
            sees = w.visibility()
            assert int(row["visible"]) == int(sees.any()) == int(vis_flag)
            for i in range(3):
                assert float(row[f"uav{i + 1}_x"]) == pytest.approx(w.east[i], abs=1e-3)
                assert float(row[f"uav{i + 1}_y"]) == pytest.approx(w.north[i], abs=1e-3)
                assert float(row[f"uav{i + 1}_z"]) == pytest.approx(w.altitude[i], abs=1e-3)
                assert float(row[f"uav{i + 1}_roll_deg"]) == pytest.approx(math.degrees(w.roll[i]), abs=1e-3)
                assert int(row[f"uav{i + 1}_sees"]) == int(sees[i])
            if k == 2:
                assert row["visible"] == "1"
    finally:
        writer.close()
    with TruthLogWriter(tmp_path / "t2.csv", 3) as wr2:
        wr2.write(w)
    assert len((tmp_path / "t2.csv").read_text().splitlines()) == 2


def test_a_hidden_turn_gain_slows_the_turn_and_1_changes_nothing() -> None:
    roll = math.radians(30.0)

    def yaw_rate(gain: float | None) -> float:
        w = World(SC, seed=0) if gain is None else World(SC, seed=0, turn_gain=gain)
        w.roll_cmd[:] = roll
        w.step(5.0)  # the roll has settled (tau 0.25 s)
        y0 = w.yaw.copy()
        w.step(1.0)
        return float(((w.yaw - y0 + math.pi) % (2 * math.pi) - math.pi)[0])

    coordinated = GRAVITY_MPS2 * math.tan(roll) / SC.vehicle.airspeed_mps
    assert yaw_rate(None) == pytest.approx(coordinated, rel=1e-3)
    assert yaw_rate(1.0) == yaw_rate(None)  # bit for bit
    assert yaw_rate(0.7) == pytest.approx(0.7 * coordinated, rel=1e-3)
    with pytest.raises(ValueError, match="turn_gain"):
        World(SC, seed=0, turn_gain=0.0)
