"""tools.link_sweep: the grid runs one live campaign per cell, resumes, and summarises."""

from __future__ import annotations

import json

from tools.campaigns import link_sweep, live_campaign


def _fake_campaign(calls):
    def fake(args):
        calls.append(args)
        out = args[args.index("--out") + 1]
        link = args[args.index("--link") + 1] if "--link" in args else ""
        bad = "loss=0.5" in link
        runs = [{"scenario": "urban1", "seed": s, "status": "ok", "visible_s": 100.0 - (20 if bad else 0) - s,
                 "min_sep_m": 70.0 + s, "vehicles_lost": [2] if bad and s == 1 else [],
                 "link_loss_max": 0.5 if bad else 0.1} for s in (0, 1)]
        from pathlib import Path

        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "live_summary.json").write_text(json.dumps({"runs": runs}), encoding="utf-8")
        return 0
    return fake


def test_grid_cells_table_figure_and_resume(tmp_path, monkeypatch):
    calls: list[list[str]] = []
    monkeypatch.setattr(live_campaign, "main", _fake_campaign(calls))
    argv = ["--scenarios", "urban1", "--seeds", "0-1", "--loss", "0,0.5", "--delay", "0,0.1", "--out", str(tmp_path)]
    assert link_sweep.main(argv) == 0
    assert len(calls) == 4
    assert not any("--link" in c for c in calls if c[c.index("--out") + 1].endswith("loss0-delay0"))
    assert any("all:loss=0.5,delay=0.1" in c for c in calls)
    md = (tmp_path / "link_sweep.md").read_text(encoding="utf-8")
    assert "| 50 % | 0.1 | 2 | 79.5 | 79 | 70.0 | 1 | 50.0 % |" in md
    assert "| 0 % | 0 | 2 | 99.5 | 99 | 70.0 | 0 | 10.0 % |" in md
    assert (tmp_path / "visibility_vs_loss.png").stat().st_size > 1000
    rows = (tmp_path / "link_sweep.csv").read_text(encoding="utf-8").splitlines()
    assert len(rows) == 1 + 8
    # resumable: done cells are read, not run again
    calls.clear()
    assert link_sweep.main(argv) == 0
    assert calls == []


def test_summarise_counts_failures():
    rows = [{"loss": 0.1, "delay": 0.0, "status": "ok", "visible_s": 90, "min_sep_m": 60, "vehicles_lost": [],
             "link_loss_max": 0.1},
            {"loss": 0.1, "delay": 0.0, "status": "failed (exit 1)", "visible_s": None, "min_sep_m": None,
             "vehicles_lost": None, "link_loss_max": None}]
    (c,) = link_sweep.summarise(rows)
    assert c["runs"] == 2 and c["failed"] == 1 and c["mean_visible_s"] == 90 and c["min_sep_m"] == 60
