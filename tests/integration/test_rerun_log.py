"""The run's Rerun recording: simulator truth + planner estimate, two processes, one .rrd.

The simulator side runs in a child process (as in a real run) and the planner side in
this one; both log a short urban1 run into the same recording id, each into its own
part, and :func:`merge_recordings` makes the single file that is read back here.
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.adapters.rerun_log import (
    RerunLogger,
    merge_recordings,
    new_recording_id,
    part_path,
)
from gcs_planner.contract import Decision, TargetFix, UavObs
from protocol.rerun_sinks import rerun_cli_binary
from sim_vehicle.scenario import load_scenario
from sim_vehicle.world import World
from tests.helpers.net import free_tcp_port, wait_tcp
from tests.helpers.rerun import read_rrd, seconds

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

SEED = 3
DT = 0.5
STEPS = 16  # 8 s of sim time
HORIZON = 6

SIM_SIDE = textwrap.dedent("""
    import sys
    from sim_vehicle.rerun_truth import TruthRecorder
    from sim_vehicle.scenario import load_scenario
    from sim_vehicle.world import World
    path, rid, seed, steps, dt = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
    world = World(load_scenario("urban1"), seed=seed)
    rec = TruthRecorder.from_specs([f"save={path}"], rid, strict=True)
    for _ in range(steps):
        world.step(dt)
        rec.log_truth(world)
    rec.log_event(world.t_s, "simulator finished", "info")
    rec.close()
""")


def _obs(world: World) -> list[UavObs]:
    return [UavObs(i + 1, float(world.east[i]), float(world.north[i]), float(world.altitude[i]),
                   float(world.yaw[i]), float(world.roll[i]), float(world.airspeed[i]),
                   float(world.roll_limit[i]), float(world.tan_fov[i])) for i in range(world.n)]


def _decision(world: World, rng: np.random.Generator, solve_s: float) -> Decision:
    """A realistic decision: straight-ahead predictions, a filtered-looking estimate."""
    n = world.n
    plan = rng.uniform(-0.4, 0.4, size=(n, HORIZON))
    k = np.arange(1, HORIZON + 1)[None, :]
    vel = world.ground_velocity
    paths = np.stack([world.east[:, None] + vel[:, :1] * k, world.north[:, None] + vel[:, 1:] * k], axis=-1)
    tgt, tvel = world.target_state()
    est_pos = tgt + rng.normal(0.0, 3.0, 2)
    target_pred = est_pos[None, :] + tvel[None, :] * k.T
    cov2 = np.array([[16.0, 4.0], [4.0, 9.0]])
    est_cov = np.eye(6)
    est_cov[:2, :2] = cov2
    return Decision(
        t_s=world.t_s, sysids=tuple(range(1, n + 1)), roll_cmd=plan[:, 0], plan=plan,
        predicted_paths=paths, target_pred=target_pred,
        target_cov=np.repeat(cov2[None], HORIZON, axis=0) * k.T[:, :, None],
        target_est=np.concatenate([est_pos, tvel, [0.0, 0.0]]), target_est_cov=est_cov,
        cost=float(rng.uniform(0.5, 2.0)), nfev=1200, solve_s=solve_s,
        info={"target_hypotheses": np.stack([target_pred + [[20.0, 0.0]], target_pred - [[20.0, 0.0]]])},
    )


def test_two_processes_one_recording(tmp_path: Path) -> None:
    rid = new_recording_id()
    out = tmp_path / "run.rrd"
    sim_part, planner_part = part_path(out, "sim"), part_path(out, "planner")
    sim = subprocess.Popen([sys.executable, "-c", SIM_SIDE, str(sim_part), rid, str(SEED), str(STEPS), str(DT)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    scenario = load_scenario("urban1")
    world = World(scenario, seed=SEED)  # the planner's view of the same deterministic run
    rng = np.random.default_rng(7)
    lg = RerunLogger.from_specs([f"save={planner_part}"], rid, app="planner", blueprint=True, strict=True)
    assert lg.enabled
    lg.log_scenario(scenario)
    lg.log_event(0.0, "planner started (cro)")
    n_fixes = 0
    for step in range(STEPS):
        world.step(DT)
        lg.log_uavs(world.t_s, _obs(world))
        for det in world.detections():
            lg.log_fix(TargetFix(det.uav_index + 1, det.t_s, det.position, det.velocity, det.h_acc_m))
            n_fixes += 1
        if step % 2 == 1:
            d = _decision(world, rng, solve_s=0.05 + 0.01 * step)
            lg.log_decision(d, _obs(world))
            world.set_roll_commands(d.roll_cmd)
            lg.log_metrics(world.t_s, fixes_total=float(n_fixes), bogus=float("nan"))
    lg.log_event(world.t_s, "vehicle 2 lost", "warning")
    lg.close()
    _, err = sim.communicate(timeout=40)
    assert sim.returncode == 0, err

    merged = merge_recordings([planner_part, sim_part], out)
    assert merged == out and out.is_file()

    from rerun.chunk import RrdReader

    verify = subprocess.run([str(rerun_cli_binary()), "rrd", "verify", str(out)], capture_output=True, timeout=30)
    assert verify.returncode == 0, verify.stderr

    reader = RrdReader(str(out))
    recs = reader.recordings()
    assert [(r.application_id, r.recording_id) for r in recs] == [("cotrack", rid)]
    assert len(reader.blueprints()) == 1
    schema = reader.store().schema()  # the merged file has a footer: the lazy store works
    assert {"sim_time", "decision"} <= {c.name for c in schema.index_columns()}

    ents = read_rrd(out)
    expected = ["/world", "/world/buildings", "/world/area", "/world/target/truth", "/world/target/truth_trail",
                "/world/target/estimate", "/world/target/covariance", "/world/target/prediction",
                "/world/target/hypotheses", "/metrics/cost", "/metrics/decision_time_s", "/metrics/nfev", "/metrics/visibility/truth",
                "/metrics/visibility/detected", "/metrics/separation/limit", "/metrics/separation/truth_min",
                "/metrics/fixes_total", "/events/planner", "/events/sim"]
    for sysid in (1, 2, 3):
        expected += [f"/world/uav/{sysid}/{leaf}" for leaf in ("pose", "pose/airframe", "trail", "footprint",
                                                               "los", "plan")]
        expected += [f"/metrics/roll_cmd/{sysid}", f"/metrics/roll/{sysid}", f"/world/truth/uav/{sysid}"]
    expected += ["/metrics/separation/1-2", "/metrics/separation/1-3", "/metrics/separation/2-3",
                 "/metrics/separation/min"]
    missing = [e for e in expected if e not in ents]
    assert not missing, f"missing entities: {missing}"
    assert "/metrics/bogus" not in ents or ents["/metrics/bogus"].rows == 0  # NaN skipped

    assert ents["/world/buildings"].static
    assert len(ents["/world/buildings"].columns["Boxes3D:centers"][0]) == len(scenario.buildings)
    # Truth from the other process, on sim_time, every sample.
    truth = ents["/world/target/truth"]
    np.testing.assert_allclose(sorted(seconds(truth.columns["sim_time"])), DT * np.arange(1, STEPS + 1))
    final_truth = World(scenario, seed=SEED)
    final_truth.step(DT * STEPS)
    assert truth.columns["Points3D:positions"][-1][0][:2] == pytest.approx(final_truth.target_state()[0], abs=1e-3)
    # Pose carries position and a unit quaternion; decisions are on the decision timeline.
    pose = ents["/world/uav/1/pose"]
    assert pose.rows == STEPS
    q = np.array(pose.columns["Transform3D:quaternion"][-1]).ravel()
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-5)
    cost = ents["/metrics/cost"]
    assert cost.rows == STEPS // 2 and sorted(cost.columns["decision"]) == list(range(STEPS // 2))
    sep = {p: np.array(ents[f"/metrics/separation/{p}"].columns["Scalars:scalars"]).ravel()
           for p in ("1-2", "1-3", "2-3", "min")}
    assert np.all(sep["1-2"] > 0) and np.all(np.isfinite(sep["1-2"]))
    np.testing.assert_allclose(sep["min"], np.minimum(np.minimum(sep["1-2"], sep["1-3"]), sep["2-3"]), rtol=1e-6)
    detected = np.array(ents["/metrics/visibility/detected"].columns["Scalars:scalars"]).ravel()
    assert (detected.sum() > 0) == (n_fixes > 0)
    if n_fixes:
        fix_ents = [e for name, e in ents.items() if name.startswith("/world/target/fixes/")]
        assert sum(e.rows for e in fix_ents) == n_fixes
    # 2-sigma half axes of [[16, 4], [4, 9]]: largest eigenvalue (25 + sqrt(113)) / 2.
    cov = ents["/world/target/covariance"].columns["Ellipsoids3D:half_sizes"][-1][0]
    assert max(cov[:2]) == pytest.approx(2 * math.sqrt((25 + math.sqrt(25**2 - 4 * 128)) / 2), rel=1e-5)
    planner_events = [t for row in ents["/events/planner"].columns["TextLog:text"] for t in row]
    sim_events = [t for row in ents["/events/sim"].columns["TextLog:text"] for t in row]
    assert planner_events == ["planner started (cro)", "vehicle 2 lost"]
    assert sim_events == ["simulator finished"]
    assert [lv for row in ents["/events/planner"].columns["TextLog:level"] for lv in row] == ["INFO", "WARN"]


def test_merge_tolerates_a_killed_part_and_missing_parts(tmp_path: Path) -> None:
    """A process killed mid-run leaves a part without footer: it still merges."""
    rid = new_recording_id()
    killed = tmp_path / "run.sim.rrd"
    code = textwrap.dedent(f"""
        import os, rerun as rr
        rec = rr.RecordingStream("cotrack", recording_id={rid!r}, make_default=False)
        rec.set_sinks(rr.FileSink({str(killed)!r}))
        for i in range(5):
            rec.set_time("sim_time", duration=float(i))
            rec.log("/world/target/truth", rr.Points3D([[i, 0, 0]]))
        rec.flush()
        os._exit(9)  # no footer, like a SIGKILL
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=30)
    assert proc.returncode == 9
    out = tmp_path / "run.rrd"
    merge_recordings([tmp_path / "run.planner.rrd", killed], out)  # planner part missing: skipped
    ents = read_rrd(out)
    assert ents["/world/target/truth"].rows == 5
    with pytest.raises(FileNotFoundError):
        merge_recordings([tmp_path / "nope.rrd"], tmp_path / "x.rrd")


def test_serve_and_save_together(tmp_path: Path) -> None:
    """``serve`` hosts the data on 127.0.0.1 and a web viewer; ``save`` still writes the file."""
    import urllib.request

    grpc_port, web_port = free_tcp_port(), free_tcp_port()
    path = tmp_path / "p.rrd"
    lg = RerunLogger.from_specs([f"serve={grpc_port}:{web_port}", f"save={path}"], new_recording_id(), strict=True)
    try:
        assert lg.web_url is not None and lg.web_url.startswith(f"http://127.0.0.1:{web_port}/?url=")
        assert any(lg.web_url in n for n in lg.notices)
        wait_tcp(grpc_port)
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=10) as resp:
            assert resp.status == 200 and b"<html" in resp.read(4096).lower()
        lg.log_event(1.0, "hello")
    finally:
        lg.close()
    assert read_rrd(path)["/events/planner"].rows == 1


def test_connect_streams_to_a_running_viewer_and_skips_a_missing_one(tmp_path: Path) -> None:
    """``connect=URL`` delivers to a listening rerun server; with none it is skipped quickly."""
    import time

    port = free_tcp_port()
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    t0 = time.monotonic()
    lg = RerunLogger.from_specs([f"connect={url}"], new_recording_id())
    assert not lg.enabled and any("no viewer listening" in n for n in lg.notices)
    assert time.monotonic() - t0 < 4.0

    recv = tmp_path / "recv.rrd"
    server = subprocess.Popen([str(rerun_cli_binary()), "--port", str(port), "--bind", "127.0.0.1",
                               "--save", str(recv)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_tcp(port, 20.0)
        rid = new_recording_id()
        lg = RerunLogger.from_specs([f"connect={url}"], rid, strict=True)
        assert lg.enabled
        lg.log_scenario(load_scenario("urban1"))
        lg.log_event(2.0, "over the wire")
        lg.close()
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:  # the server writes as it receives
            try:
                if recv.is_file() and "/events/planner" in read_rrd(recv):
                    break
            except (ValueError, OSError, RuntimeError):  # a file still being written (no store
                pass  # yet, or a frame cut short: rerun raises RuntimeError for that)
            time.sleep(0.1)
    finally:
        server.terminate()
        server.wait(timeout=10)
    ents = read_rrd(recv)
    assert ents["/events/planner"].rows == 1 and ents["/world/buildings"].static
