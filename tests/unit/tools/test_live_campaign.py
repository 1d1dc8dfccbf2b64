"""tools.live_campaign: lockstep by default, own ports per run, parallel workers, wall time per run."""

from __future__ import annotations

import csv
import json
import threading

import tools.campaigns.live_campaign as lc


def _spec(**kw):
    spec = {"scenario": "urban1", "seed": 3, "method": "cro", "speedup": 0.0, "lockstep": True,
            "links": ["all:loss=0.3,delay=0.1", "2:dup=0.1"], "extra": ["--max-evals", "50"],
            "run_dir": "/tmp/x", "base_port": 20000}
    spec.update(kw)
    return spec


def test_demo_command_is_lockstep_with_links_and_its_own_ports():
    cmd = lc.demo_command(_spec(), 20500)
    i = cmd.index("--base-port")
    assert cmd[i + 1] == "20500" and "--lockstep" in cmd
    assert cmd[cmd.index("--speedup") + 1] == "0"
    links = [cmd[j + 1] for j, c in enumerate(cmd) if c == "--link"]
    assert links == ["all:loss=0.3,delay=0.1", "2:dup=0.1"] and cmd[-2:] == ["--max-evals", "50"]
    assert "--lockstep" not in lc.demo_command(_spec(lockstep=False, speedup=4.0), 20500)


def test_runs_go_in_parallel_with_distinct_ports_and_report_their_wall_time(tmp_path, monkeypatch):
    seen: list[dict] = []
    running = {"now": 0, "max": 0}
    lock = threading.Lock()
    both = threading.Barrier(2, timeout=30)

    def fake_run(spec):
        with lock:
            seen.append(spec)
            running["now"] += 1
            running["max"] = max(running["max"], running["now"])
        both.wait()  # two runs at once, or this times out
        with lock:
            running["now"] -= 1
        row = {k: None for k in lc.COLUMNS}
        row.update(scenario=spec["scenario"], seed=spec["seed"], method=spec["method"], lockstep=spec["lockstep"],
                   status="ok", visible_s=10.0, min_sep_m=50.0, detected_s=9.0, decisions=20, p50_ms=5.0,
                   p95_ms=9.0, vehicles_lost=[], link_loss_max=0.3, wall_s=12.5, load1=1.0,
                   base_port=spec["base_port"], cmd="x")
        return row

    monkeypatch.setattr(lc, "run_one", fake_run)
    rc = lc.main(["--scenarios", "urban1", "--seeds", "0-3", "--workers", "2", "--out", str(tmp_path),
                  "--link", "all:loss=0.3"])
    assert rc == 0 and running["max"] == 2
    assert len({s["base_port"] for s in seen}) == 4 and all(s["lockstep"] and s["speedup"] == 0.0 for s in seen)
    assert all(s["links"] == ["all:loss=0.3"] for s in seen)
    rows = list(csv.DictReader(open(tmp_path / "live_summary.csv", encoding="utf-8")))
    assert [r["seed"] for r in rows] == ["0", "1", "2", "3"] and all(r["wall_s"] == "12.5" for r in rows)
    assert "| 12.5 |" in (tmp_path / "live_table.md").read_text(encoding="utf-8")
    assert json.loads((tmp_path / "live_summary.json").read_text())["runs"][0]["lockstep"] is True


def test_no_lockstep_needs_a_positive_speedup(capsys):
    assert lc.main(["--no-lockstep", "--speedup", "0"]) == 2
    assert "--speedup must be > 0" in capsys.readouterr().err
