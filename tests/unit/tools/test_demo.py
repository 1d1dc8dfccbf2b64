"""tools.demo without processes: argument checks, the two command lines, truth metrics.

A bad argument must give one line on stderr and exit 2 before anything is started or
written (no child process, no run directory).
"""

from __future__ import annotations

import csv
import math
import subprocess
from pathlib import Path

import pytest

from sim_vehicle.scenario import load_scenario
from sim_vehicle.truth_log import truth_log_header
from tools import demo


@pytest.fixture
def no_processes(monkeypatch, tmp_path):
    """Fail the test if the demo tries to start a child; run in an empty directory."""
    def _forbidden(*a, **k):
        raise AssertionError(f"the demo started a process: {a[:2]}")

    monkeypatch.setattr(demo, "OwnedChild", _forbidden)
    monkeypatch.setattr(subprocess, "Popen", _forbidden)
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize(("argv", "expect"), [
    (["--method", "foo"], "--method must be one of cro, ga, pso, cmaes, lgvf, random"),
    (["--count", "0"], "--count"),
    (["--count", "-2"], "--count"),
    (["--speedup", "-1"], "--speedup"),
    (["--speedup", "0"], "--speedup"),
    (["--speedup", "nan"], "--speedup"),
    (["--duration", "0"], "--duration"),
    (["--duration", "-5"], "--duration"),
    (["--duration", "inf"], "--duration"),
    (["--seed", "-1"], "--seed"),
    (["--max-evals", "0"], "--max-evals"),
    (["--roll-lag", "-0.2"], "--roll-lag"),
    (["--base-port", "80"], "--base-port"),
    (["--base-port", "65530"], "--base-port"),
    (["--scenario", "no/such/file.toml"], "--scenario"),
    (["--link-outage", "1:5"], "--link-outage"),
    (["--link-outage", "4:5:10"], "no vehicle 4"),
    (["--count", "x"], "--count"),  # argparse's own error: one line too
    (["--planner-executor", "gpu"], "--planner-executor"),
    (["--link", "all:loss=2"], "--link 'all:loss=2': loss must be a probability"),
    (["--link", "all:lose=0.1"], "--link"),
    (["--link", "4:loss=0.1"], "no vehicle 4"),
    (["--lockstep", "--speedup", "-1"], "--speedup"),
    (["--autopilot", "px4"], "--autopilot"),
    (["--arduplane", "/bin/true"], "--arduplane and --arduplane-defaults need --autopilot arduplane"),
    (["--autopilot", "arduplane", "--arduplane", "/no/such/arduplane"], "/no/such/arduplane (from --arduplane) does not exist"),
    (["--autopilot", "arduplane", "--lockstep"], "--lockstep cannot be used with --autopilot arduplane: ArduPilot's lockstep"),
    (["--autopilot", "arduplane", "--roll-lag", "0.5"], "--roll-lag cannot be used with --autopilot arduplane"),
    (["--autopilot", "arduplane", "--link", "all:loss=0.1", "--link-outage", "1:5:9"],
     "--link, --link-outage cannot be used with --autopilot arduplane"),
])
def test_bad_arguments_exit_2_with_one_line_and_start_nothing(no_processes, capsys, argv, expect) -> None:
    run_dir = no_processes / "run"
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(demo.main([*argv, "--run-dir", str(run_dir)]))
    assert exc.value.code == 2
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0] and lines[0].startswith("gcs-planner demo: error: "), err
    assert out == ""
    assert not run_dir.exists() and not (no_processes / "runs").exists()


def test_a_broken_scenario_file_is_reported_by_name(no_processes, capsys) -> None:
    bad = no_processes / "bad.toml"
    bad.write_text('name = "x"\n[area]\nx_min = "a"\n', encoding="utf-8")
    assert demo.main(["--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and len(err.strip().splitlines()) == 1
    assert not (no_processes / "runs").exists()


def test_command_lines_pass_everything_through(tmp_path) -> None:
    args = demo.build_parser().parse_args(["--count", "2", "--method", "lgvf", "--duration", "30",
                                           "--speedup", "8", "--seed", "3", "--roll-lag", "0.4",
                                           "--link-outage", "2:5:9", "--max-evals", "50", "--no-rerun"])
    plan = demo.validate(args)
    assert (plan.count, plan.duration_s) == (2, 30.0)
    gcs, sim = demo.build_commands(args, plan, tmp_path, 15000, "rid", viewer=False)

    def opt(cmd: list[str], name: str) -> str:
        return cmd[cmd.index(name) + 1]

    assert opt(gcs, "--method") == "lgvf" and opt(gcs, "--fleet") == "2" and opt(gcs, "--duration") == "30.0"
    assert opt(gcs, "--max-evals") == "50" and "--rerun" not in gcs
    assert opt(sim, "--count") == "2" and opt(sim, "--base-port") == "15000" and opt(sim, "--speedup") == "8.0"
    assert opt(sim, "--roll-lag") == "0.4" and opt(sim, "--link-outage") == "2:5:9"
    assert opt(sim, "--seed") == opt(gcs, "--sim-seed")
    # the simulator runs until the demo stops it after the ground station; its truth log stops at the duration
    assert "--duration" not in sim and opt(sim, "--truth-duration") == "30.0"
    default = demo.validate(demo.build_parser().parse_args([]))
    assert (default.count, default.duration_s) == (3, load_scenario("urban1").timing.duration_s)
    gcs0, sim0 = demo.build_commands(demo.build_parser().parse_args([]), default, tmp_path, 15000, "r", False)
    assert "--roll-lag" not in sim0  # default: no hidden lag
    assert opt(sim0, "--rerun-recording-id") == opt(gcs0, "--recording-id") == "r"  # one recording
    assert opt(sim0, "--rerun").startswith("save=") and opt(gcs0, "--rerun").startswith("save=")
    assert opt(sim0, "--rerun") != opt(gcs0, "--rerun")  # each process saves its own part


def test_lockstep_and_links_pass_through_to_both_command_lines(tmp_path) -> None:
    args = demo.build_parser().parse_args(["--lockstep", "--speedup", "0", "--link", "all:loss=0.1",
                                           "--link", "2:delay=0.2,jitter=0.1", "--no-rerun"])
    plan = demo.validate(args)
    gcs, sim = demo.build_commands(args, plan, tmp_path, 15000, "rid", viewer=False)
    assert "--lockstep" in gcs and "--lockstep" in sim
    assert [sim[k + 1] for k, a in enumerate(sim) if a == "--link"] == ["all:loss=0.1", "2:delay=0.2,jitter=0.1"]
    assert sim[sim.index("--speedup") + 1] == "0.0"
    assert float(gcs[gcs.index("--timeout") + 1]) > plan.duration_s  # no division by the speed-up 0
    # without --lockstep neither process gets it, and no --link unless asked
    args = demo.build_parser().parse_args(["--no-rerun"])
    gcs, sim = demo.build_commands(args, demo.validate(args), tmp_path, 15000, "rid", viewer=False)
    assert "--lockstep" not in gcs and "--lockstep" not in sim and "--link" not in sim


def _truth_csv(path: Path, t_end: float, n: int = 2) -> None:
    cols = truth_log_header(n)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for k in range(1, int(t_end) + 1):
            row = {c: "0" for c in cols}
            row.update(t=f"{k:.3f}", visible=str(int(k % 2 == 0)), uav1_x="0", uav2_x=str(100.0 + k),
                       uav1_z="200", uav2_z="200")
            w.writerow(row)


def test_truth_metrics_of_a_100_row_log(tmp_path) -> None:
    path = tmp_path / "truth.csv"
    _truth_csv(path, 100.0)
    m = demo.truth_metrics(path, 1.0, 100.0)
    assert m["rows"] == 100 and m["visible_s"] == 50.0
    assert m["min_sep_m"] == pytest.approx(101.0) and m["max_sep_m"] == pytest.approx(200.0)
    _truth_csv(path, 104.0)  # a log that ran on: rows past the duration are not counted
    assert demo.truth_metrics(path, 1.0, 100.0)["rows"] == 100
    assert math.isclose(demo.truth_metrics(path, 1.0, 100.0)["visible_s"], 50.0)


def test_help_is_plain_text() -> None:
    text = demo.build_parser().format_help()
    assert "``" not in text and ":mod:" not in text and ":class:" not in text
    assert "cotrack quick start" in text and "--roll-lag" in text


def test_no_arduplane_binary_anywhere_is_a_usage_error(no_processes, capsys, monkeypatch) -> None:
    monkeypatch.delenv("ARDUPLANE", raising=False)
    monkeypatch.setenv("PATH", str(no_processes))  # no arduplane on it
    run_dir = no_processes / "run"
    assert demo.main(["--autopilot", "arduplane", "--run-dir", str(run_dir)]) == demo.EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no ArduPlane SITL binary: give --arduplane PATH, $ARDUPLANE" in err[0], err
    assert not run_dir.exists()


def test_arduplane_command_lines_give_the_simulator_one_autopilot_per_uav(tmp_path) -> None:
    binary = tmp_path / "arduplane"
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    args = demo.build_parser().parse_args(["--autopilot", "arduplane", "--arduplane", str(binary), "--count", "2",
                                           "--duration", "30", "--speedup", "4", "--no-rerun"])
    plan = demo.validate(args)
    assert plan.arduplane is not None and plan.arduplane.binary == binary.resolve()
    assert [v.sysid for v in plan.arduplane.vehicles] == [1, 2]
    urls = ["tcp:127.0.0.1:5772", "tcp:127.0.0.1:5782"]
    gcs, sim = demo.build_commands(args, plan, tmp_path, 15000, "rid", False, urls)
    assert [sim[k + 1] for k, a in enumerate(sim) if a == "--autopilot"] == urls
    assert sim[sim.index("--speedup") + 1] == "4.0" and "--lockstep" not in sim + gcs
    # the autopilots' clock counts from their boot: the simulator runs until the demo stops it
    assert "--duration" not in sim and "--truth-duration" not in sim  # the world's clock starts late
    assert gcs[gcs.index("--fleet") + 1] == "2" and gcs[gcs.index("--duration") + 1] == "30.0"
    # the target waits for the hand-over by default; --target-start ready lets it drive from the start
    assert sim[sim.index("--target-start") + 1] == "engaged"
    ready = demo.build_parser().parse_args(["--autopilot", "arduplane", "--arduplane", str(binary), "--count", "2",
                                            "--target-start", "ready", "--no-rerun"])
    _, sim_ready = demo.build_commands(ready, demo.validate(ready), tmp_path, 15000, "rid", False, urls)
    assert sim_ready[sim_ready.index("--target-start") + 1] == "ready"
    with pytest.raises(ValueError, match="1 autopilot URLs for 2 vehicles"):
        demo.build_commands(args, plan, tmp_path, 15000, "rid", False, urls[:1])


def test_truth_metrics_window_starts_where_asked(tmp_path) -> None:
    path = tmp_path / "truth.csv"
    _truth_csv(path, 100.0)
    m = demo.truth_metrics(path, 1.0, 20.0, start_s=60.0)  # rows 61..80
    assert m["rows"] == 20 and m["visible_s"] == 10.0 and m["min_sep_m"] == pytest.approx(161.0)


def test_truth_window_follows_the_ground_station_run() -> None:
    done = {"sim_time_s": 100.4, "extra": {"first_decision_t_s": 0.4}}
    assert demo._truth_window(done, 100.0, None) == (0.0, 100.0)
    stopped = {"sim_time_s": 37.0, "extra": {"first_decision_t_s": 0.5}}  # a signal at 37 s
    assert demo._truth_window(stopped, 100.0, None) == (0.0, pytest.approx(36.5))
    assert demo._truth_window({}, 100.0, None) == (0.0, 100.0)  # no summary: the scenario's duration
    # around ArduPlane: the ground station's clock is the autopilots' (boot at 0), the world's starts later
    ap = {"sim_time_s": 479.2, "extra": {"first_decision_t_s": 459.2}}
    assert demo._truth_window(ap, 20.0, 28.0) == (28.0, pytest.approx(20.0))


def test_world_time_of_the_first_decision_from_the_two_lines_wall_times() -> None:
    assert demo.world_time_of_first_decision(4.0, 100.0, 107.25) == pytest.approx(29.0)
    assert demo.world_time_of_first_decision(4.0, None, 107.25) is None
    assert demo.world_time_of_first_decision(4.0, 100.0, None) is None
    assert demo.world_time_of_first_decision(4.0, 100.0, 99.0) == 0.0  # never before the world's start


def test_the_first_decision_mark_is_what_the_ground_station_logs() -> None:
    import inspect

    from gcs_planner import decision_loop

    assert demo.FIRST_DECISION_MARK.replace("t=", "t=%.2f") in inspect.getsource(decision_loop)
