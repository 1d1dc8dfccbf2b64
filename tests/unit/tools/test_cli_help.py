"""The commands' shared command line: plain --help text, the one seed and time grammar, the old names."""

from __future__ import annotations

import importlib

import pytest

import tools
from tools.cli import parse_seeds, parse_times, plain, summary_line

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


@pytest.mark.parametrize(("text", "seeds"), [("0-9", list(range(10))), ("0,3,5", [0, 3, 5]),
                                             ("0-2,7", [0, 1, 2, 7]), (" 5 , 1-2 ", [1, 2, 5]), ("3,3", [3])])
def test_seed_lists(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "5-2", "-1", "0-", "1.5"])
def test_bad_seed_lists_are_refused_clearly(text):
    with pytest.raises(ValueError, match="seed list"):
        parse_seeds(text)


def test_time_lists():
    assert parse_times("10,20.5") == (10.0, 20.5)
    with pytest.raises(ValueError, match="time list"):
        parse_times("10,x")


@pytest.mark.parametrize("old", sorted(tools.COMMANDS))
def test_old_command_names_are_the_moved_modules(old):
    assert importlib.import_module(old) is importlib.import_module(tools.COMMANDS[old])
