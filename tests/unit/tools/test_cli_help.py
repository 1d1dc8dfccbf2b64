"""The commands' shared command line: plain --help text, the one seed and time grammar, the old names."""

from __future__ import annotations

import importlib

import pytest

import tools
from tools.cli import (
    ToolParser,
    comma_list,
    command_name,
    overrides_of,
    parse_seeds,
    parse_times,
    plain,
    summary_line,
)

#: Every command of tools.COMMANDS, and the scenario generator (a module of its own name).
TOOLS = sorted(name.removeprefix("tools.") for name in tools.COMMANDS) + ["scenario_gen"]


def test_every_documented_command_is_checked():
    assert {"ablation_cro", "bench_estimator", "bench_live", "bench_planner", "bench_sim", "benchmark",
            "experiment", "late_start", "link_sweep", "live_campaign", "loss_analysis", "report",
            "scenario_gen"} <= set(TOOLS)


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


@pytest.mark.parametrize("name", TOOLS)
def test_tool_help_names_the_command_users_type(name, capsys):
    """``usage: python -m tools.bench_planner``, not the moved module's file name (``planner.py``)."""
    mod = importlib.import_module(f"tools.{name}")
    with pytest.raises(SystemExit):
        mod.main(["--help"])
    out = capsys.readouterr().out
    assert out.startswith(f"usage: python -m tools.{name} "), out.splitlines()[0]


def test_command_name_maps_moved_modules_to_their_documented_names():
    assert command_name("tools.bench.planner") == "python -m tools.bench_planner"
    assert command_name("tools.campaigns.experiment") == "python -m tools.experiment"
    assert command_name("tools.scenario_gen") == "python -m tools.scenario_gen"


def test_a_bad_option_value_is_refused_by_the_parser_with_its_message(capsys):
    from tools.campaigns import late_start

    with pytest.raises(SystemExit) as exc:
        late_start.main(["--seeds", "3-1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "python -m tools.late_start: error: argument --seeds: bad seed list '3-1'" in err
    with pytest.raises(SystemExit):
        late_start.main(["--workers", "0"])
    assert "--workers: must be >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        late_start.main(["--set", "max_evals"])
    assert "--set expects KEY=VALUE" in capsys.readouterr().err


def test_comma_lists_and_overrides():
    assert comma_list("cro, ga,,cro") == ["cro", "ga"]
    assert comma_list(["urban1,urban2", "urban1", " dense "]) == ["urban1", "urban2", "dense"]
    ap = ToolParser("tools.campaigns.experiment", None)
    ap.add_overrides()
    ap.add_max_evals()
    args = ap.parse_args(["--set", "cro.c1 = 0.3", "--max-evals", "40", "--set", "w=a=b"])
    assert overrides_of(args) == [("cro.c1", "0.3"), ("w", "a=b"), ("max_evals", 40)]
    assert ap.command_line(["--max-evals", "40"]) == "python -m tools.experiment --max-evals 40"


def test_fail_reports_like_argparse_and_returns_the_status(capsys):
    ap = ToolParser("tools.reports.report", None)
    assert ap.fail("no runs") == 2 and ap.fail("late", status=1) == 1
    assert capsys.readouterr().err == "python -m tools.report: error: no runs\npython -m tools.report: error: late\n"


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
