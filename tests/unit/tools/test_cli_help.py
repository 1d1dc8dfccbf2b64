"""Every command's --help is plain text: no reStructuredText markup reaches a terminal."""

from __future__ import annotations

import importlib

import pytest

from tools.cli import plain, summary_line

TOOLS = ["ablation_cro", "bench_estimator", "bench_live", "bench_sim", "benchmark", "experiment", "late_start",
         "link_sweep", "live_campaign", "loss_analysis", "report", "scenario_gen"]


def test_plain_strips_markup():
    assert plain("Run ``gcs-planner demo`` with :func:`tools.demo.main` and :class:`~a.B`, *not* x*y") == \
        "Run gcs-planner demo with tools.demo.main and a.B, not x*y"
    assert summary_line("``x``: first\nsecond") == "x: first"
    assert summary_line(None) == ""


@pytest.mark.parametrize("name", TOOLS)
def test_tool_help_has_no_markup(name, capsys):
    mod = importlib.import_module(f"tools.{name}")
    with pytest.raises(SystemExit) as exc:
        mod.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "usage:" in out and "``" not in out and ":func:" not in out, out
