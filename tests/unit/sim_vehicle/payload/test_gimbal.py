"""The simulated gimbals: slew bound, ROI tracking, tilt clamp, frames, and the World's pointing API."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicle.payload.gimbal import ANGLES, NEUTRAL, ROI, GimbalBank
from sim_vehicle.scenario import load_scenario
from sim_vehicle.world import World
from uavworld.camera import NADIR_PITCH, boresight, clamp_tilt, pointing_to, slew, visible_pointed
from uavworld.visibility import visible

POINTABLE = load_scenario("downtown-pointable")
NADIR = load_scenario("downtown")
TILT = math.radians(60.0)
RATE = math.radians(90.0)


def slerp_reference(yaw: float, pitch: float, yaw_cmd: float, pitch_cmd: float, max_step: float) -> tuple[float, float]:
    """The slew as numpy vector algebra (spherical linear interpolation of the boresights)."""
    a, b = boresight(yaw, pitch), boresight(yaw_cmd, pitch_cmd)
    ang = math.acos(float(np.clip(np.dot(a, b), -1.0, 1.0)))
    if ang <= max_step:
        return yaw_cmd, pitch_cmd
    s = math.sin(ang)
    if s < 1e-12:
        b, s, ang = boresight(yaw, pitch + math.pi), 1.0, math.pi
    f = max_step / ang
    v = (math.sin((1.0 - f) * ang) * a + math.sin(f * ang) * b) / s
    horiz = math.hypot(float(v[0]), float(v[1]))
    return (math.atan2(float(v[0]), float(v[1])) if horiz > 1e-12 else yaw), math.atan2(float(v[2]), horiz)


def angle_between(y0: float, p0: float, y1: float, p1: float) -> float:
    return math.acos(float(np.clip(boresight(y0, p0) @ boresight(y1, p1), -1.0, 1.0)))


@settings(max_examples=500, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-math.pi / 2, -0.05), st.floats(-math.pi, math.pi),
       st.floats(-math.pi / 2, -0.05), st.floats(1e-4, 2.0))
def test_slew_is_the_great_circle_slerp(y0: float, p0: float, y1: float, p1: float, step: float) -> None:
    yaw, pitch = slew(y0, p0, y1, p1, step)
    ey, ep = slerp_reference(y0, p0, y1, p1, step)
    assert angle_between(yaw, pitch, ey, ep) < 1e-7  # the same boresight (the yaw is degenerate straight down)
    assert pitch == pytest.approx(ep, abs=1e-9)


def test_slew_turns_through_the_vertical_for_opposite_directions() -> None:
    assert slew(0.0, 0.0, math.pi, 0.0, 0.1) == pytest.approx(slerp_reference(0.0, 0.0, math.pi, 0.0, 0.1))
    assert slew(0.3, -1.0, 0.3, -1.0, 0.0) == (0.3, -1.0)


def test_commanded_matches_the_camera_models_pointing_and_clamp() -> None:
    g = GimbalBank(3, TILT, RATE)
    pos = np.array([[0.0, 0.0, 200.0], [100.0, -50.0, 180.0], [0.0, 0.0, 200.0]])
    g.set_roi(0, (120.0, 90.0, 0.5))
    g.set_roi(1, (2000.0, -50.0, 0.0))  # beyond the tilt limit
    g.set_angles(2, 0.5, -1.0, vehicle_frame=True)
    yaw, pitch = g.commanded(pos, np.array([0.0, 0.0, 0.4]))
    for i in (0, 1):
        wy, wp = clamp_tilt(*pointing_to(pos[i], g.roi[i]), TILT)
        assert (yaw[i], pitch[i]) == pytest.approx((float(wy), float(wp)), abs=1e-12)
    assert (yaw[2], pitch[2]) == pytest.approx((0.9, -1.0))


def test_angles_command_slews_at_most_the_rate_then_lands() -> None:
    g = GimbalBank(1, TILT, RATE)
    dt = 0.02
    g.set_angles(0, math.radians(90.0), math.radians(-40.0))  # 50 deg from straight down
    pos, hdg = np.array([[0.0, 0.0, 200.0]]), np.zeros(1)
    prev = (float(g.yaw[0]), float(g.pitch[0]))
    ticks = 0
    while not (g.yaw[0] == pytest.approx(math.radians(90.0)) and g.pitch[0] == pytest.approx(math.radians(-40.0))):
        g.step(dt, pos, hdg)
        cur = (float(g.yaw[0]), float(g.pitch[0]))
        assert angle_between(*prev, *cur) <= RATE * dt + 1e-9
        prev = cur
        ticks += 1
        assert ticks < 1000
    assert ticks == math.ceil(math.radians(50.0) / (RATE * dt))  # 50 deg at 1.8 deg a tick: 28 ticks


def test_pitch_beyond_the_tilt_limit_is_clamped_and_nan_refused() -> None:
    g = GimbalBank(2, TILT, RATE)
    g.set_angles(0, 0.3, math.radians(-5.0))  # 85 deg tilt
    assert g.cmd_pitch[0] == pytest.approx(NADIR_PITCH + TILT)
    g.set_angles(1, 0.0, math.radians(10.0))  # above the horizon
    assert g.cmd_pitch[1] == pytest.approx(NADIR_PITCH + TILT)
    before = (g.mode.copy(), g.cmd_yaw.copy(), g.cmd_pitch.copy(), g.roi.copy())
    with pytest.raises(ValueError):
        g.set_angles(0, math.nan, -1.0)
    with pytest.raises(ValueError):
        g.set_roi(1, (1.0, math.inf, 0.0))
    with pytest.raises(IndexError):
        g.set_neutral(2)
    for a, b in zip(before, (g.mode, g.cmd_yaw, g.cmd_pitch, g.roi), strict=True):
        np.testing.assert_array_equal(a, b)


def test_roi_beyond_the_tilt_limit_is_looked_at_as_nearly_as_possible() -> None:
    g = GimbalBank(1, TILT, RATE)
    g.set_roi(0, (5000.0, 0.0, 0.0))  # 87.7 deg from straight down
    for _ in range(200):
        g.step(0.02, np.array([[0.0, 0.0, 200.0]]), np.zeros(1))
    assert g.yaw[0] == pytest.approx(math.pi / 2)
    assert g.pitch[0] == pytest.approx(NADIR_PITCH + TILT)


def test_vehicle_frame_yaw_turns_with_the_heading_and_neutral_looks_down() -> None:
    g = GimbalBank(1, TILT, RATE)
    pos = np.array([[0.0, 0.0, 200.0]])
    g.set_angles(0, math.radians(30.0), math.radians(-60.0), vehicle_frame=True)
    assert g.mode[0] == ANGLES
    for hdg_deg in (0.0, 45.0, 90.0):
        for _ in range(100):
            g.step(0.02, pos, np.array([math.radians(hdg_deg)]))
        assert math.degrees(float(g.yaw[0])) == pytest.approx(hdg_deg + 30.0)
    g.set_neutral(0)
    assert g.mode[0] == NEUTRAL
    for _ in range(100):
        g.step(0.02, pos, np.zeros(1))
    assert g.pitch[0] == pytest.approx(NADIR_PITCH)


def test_unknown_vehicle_state_leaves_the_gimbal_where_it_is() -> None:
    g = GimbalBank(1, TILT, RATE)
    g.set_roi(0, (100.0, 100.0, 0.0))
    g.step(0.02, np.full((1, 3), np.nan), np.full(1, np.nan))
    assert g.yaw[0] == 0.0 and g.pitch[0] == NADIR_PITCH


def test_world_roi_tracks_a_moving_vehicle_within_the_slew_rate() -> None:
    w = World(POINTABLE, seed=0)
    assert w.pointable and w.gimbals is not None
    roi = (750.0, 750.0, 0.0)
    w.set_gimbal_roi(0, roi)
    assert w.gimbals.mode[0] == ROI
    prev = w.pointing()
    for k in range(500):  # 10 s
        w.set_roll_commands(np.radians([25.0, -10.0, 0.0]))
        w.tick()
        cur = w.pointing()
        for i in range(w.n):
            assert angle_between(*prev[i], *cur[i]) <= w.gimbals.slew_rate * w.dt_phys + 1e-9
        prev = cur
        if k >= 100:  # settled: on the region of interest from where the aircraft is now
            want = clamp_tilt(*pointing_to(w.positions[0], np.array(roi)), w.gimbals.max_tilt)
            assert angle_between(*cur[0], float(want[0]), float(want[1])) < 1e-6  # acos resolves ~1.5e-8
    np.testing.assert_allclose(w.pointing()[1:], [[0.0, NADIR_PITCH]] * 2)  # not commanded: straight down


def test_world_pointable_visibility_is_the_cone_about_the_actual_pointing() -> None:
    w = World(POINTABLE, seed=3)
    tgt, _ = w.target_state()
    w.east[:] = tgt[0] + np.array([0.0, 250.0, 0.0])
    w.north[:] = tgt[1] + np.array([0.0, 0.0, -30.0])
    vis0 = w.visibility()
    want = visible_pointed(w.positions, *w.pointing().T, tgt[None, :], POINTABLE.buildings,
                           math.radians(20.0), 600.0)
    np.testing.assert_array_equal(vis0, want)
    # uav2 is 250 m off: straight down it cannot see the target; pointed at it, it can (if clear)
    assert not vis0[1]
    w.set_gimbal_roi(1, (float(tgt[0]), float(tgt[1]), 0.5))
    w.gimbals.yaw[1], w.gimbals.pitch[1] = (float(a) for a in pointing_to(w.positions[1], [*tgt, 0.5]))
    clear = visible_pointed(w.positions[1], w.gimbals.yaw[1], w.gimbals.pitch[1], tgt, POINTABLE.buildings,
                            math.radians(20.0), 600.0)
    assert bool(w.visibility()[1]) == bool(clear)
    w.set_gimbal_angles(1, 0.0, NADIR_PITCH + math.radians(50.0))
    w.gimbals.yaw[1], w.gimbals.pitch[1] = w.gimbals.cmd_yaw[1], w.gimbals.cmd_pitch[1]
    assert not w.visibility()[1]  # looking north, 50 deg over, the target is east


def test_nadir_world_points_straight_down_and_ignores_gimbal_commands() -> None:
    w = World(NADIR, seed=0)
    assert not w.pointable and w.gimbals is None
    w.set_gimbal_roi(0, (100.0, 100.0, 0.0))
    w.set_gimbal_angles(1, 1.0, -1.0)
    w.step(1.0)
    np.testing.assert_array_equal(w.pointing(), [[0.0, NADIR_PITCH]] * 3)
    tgt, _ = w.target_state()
    np.testing.assert_array_equal(w.visibility(), visible(w.positions, tgt[None, :], NADIR.buildings,
                                                          NADIR.sensor.tan_fov))


def test_the_truth_recording_draws_where_each_pointable_camera_looks(tmp_path) -> None:
    from sim_vehicle.rerun_truth import TruthRecorder, boresight_segments
    from tests.helpers.rerun import read_rrd

    w = World(POINTABLE, seed=0)
    w.set_gimbal_angles(0, 0.0, NADIR_PITCH + math.radians(45.0))
    w.step(2.0)
    segs = boresight_segments(w)
    # 45 deg north: from 200 m it meets the target's sight height 199.5 m north, within the 600 m range
    np.testing.assert_allclose(segs[0][1] - segs[0][0], [0.0, 200.0 - 0.5, -(200.0 - 0.5)], atol=1e-6)
    np.testing.assert_allclose(segs[1][1] - segs[1][0], [0.0, 0.0, -199.5], atol=1e-9)  # straight down
    path = tmp_path / "truth.rrd"
    rec = TruthRecorder.from_specs([f"save={path}"], "test-boresight", strict=True)
    rec.log_truth(w)
    rec.close()
    ents = read_rrd(path)
    assert {"/world/truth/boresight/1", "/world/truth/boresight/2", "/world/truth/boresight/3"} <= set(ents)
    nadir = World(NADIR, seed=0)
    path2 = tmp_path / "nadir.rrd"
    rec = TruthRecorder.from_specs([f"save={path2}"], "test-nadir", strict=True)
    rec.log_truth(nadir)
    rec.close()
    assert not [e for e in read_rrd(path2) if "boresight" in e]  # a nadir recording as it was


def test_truth_log_of_a_pointable_world_ends_with_each_cameras_pointing(tmp_path) -> None:
    """The added columns let an outside check re-derive what each camera saw; a nadir log has none."""
    import csv

    from sim_vehicle.truth_log import TruthLogWriter, truth_log_header

    sc = POINTABLE
    assert truth_log_header(3) == truth_log_header(3, pointable=False)
    header = truth_log_header(3, pointable=True)
    assert header[:len(truth_log_header(3))] == truth_log_header(3)  # appended: readers keep working
    assert header[len(truth_log_header(3)):] == [f"uav{i}_cam_{c}_deg" for i in (1, 2, 3) for c in ("yaw", "pitch")]
    w = World(sc, seed=2)
    tgt, _ = w.target_state()
    w.set_gimbal_roi(0, (float(tgt[0]), float(tgt[1]), 0.0))
    w.set_gimbal_angles(1, math.radians(120.0), math.radians(-50.0))
    path = tmp_path / "truth.csv"
    seen = 0
    with TruthLogWriter(path, 3, pointable=True) as log:
        for _ in range(20):
            w.step(1.0)
            log.write(w)
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == header and len(rows) == 20
    for row in rows:
        for i in range(1, 4):
            cam = [float(row[f"uav{i}_{c}"]) for c in ("x", "y", "z")]
            yaw, pitch = math.radians(float(row[f"uav{i}_cam_yaw_deg"])), math.radians(float(row[f"uav{i}_cam_pitch_deg"]))
            again = visible_pointed(cam, yaw, pitch, [float(row["target_x"]), float(row["target_y"])], sc.buildings,
                                    sc.sensor.half_angle_rad, sc.sensor.max_range_m)
            assert bool(again) == bool(int(row[f"uav{i}_sees"]))
            seen += int(row[f"uav{i}_sees"])
    assert float(rows[-1]["uav2_cam_yaw_deg"]) == pytest.approx(120.0)
    assert float(rows[-1]["uav3_cam_pitch_deg"]) == pytest.approx(-90.0)
    assert seen > 0  # the check compared some sightings, not only misses
