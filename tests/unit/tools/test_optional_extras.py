"""The 'tools' extra is optional: the processes and the demo never import matplotlib, tqdm or Dask.

Each check runs in a fresh interpreter whose import system refuses those packages
(:mod:`tests.helpers.no_extra`), so an import that crept into the ground station, the simulator
or the demo launcher fails here, as it would after ``pip install -e .`` without the extra.
``tests/integration/test_light_install.py`` runs a whole demo that way.
"""

from __future__ import annotations

import csv
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import tools
from tests.helpers.no_extra import EXTRA, without_extra_env
from tests.helpers.paths import REPO


@pytest.fixture
def no_extra(tmp_path):
    """Run ``python ARGS...`` without the extra: returns the completed process."""
    env = without_extra_env(tmp_path / "site")

    def run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=REPO, env=env,
                              timeout=timeout, check=False)

    return run


@pytest.fixture
def run_code(no_extra):
    """Run a snippet of Python (dedented) without the extra: returns the completed process."""

    def run(code: str) -> subprocess.CompletedProcess[str]:
        return no_extra("-c", textwrap.dedent(code))

    return run


def test_the_blocker_blocks(run_code):
    proc = run_code("import matplotlib.pyplot")
    assert proc.returncode != 0 and "the 'tools' extra is blocked" in proc.stderr


def test_ground_station_simulator_and_demo_import_without_the_extra(run_code):
    proc = run_code(f"""
        import importlib, sys
        for name in ("gcs_planner.app", "gcs_planner.__main__", "sim_vehicle.app", "sim_vehicle.__main__",
                     "tools.demo"):
            importlib.import_module(name)
        loaded = sorted(m for m in sys.modules if m.partition(".")[0] in {EXTRA!r})
        print("loaded:", loaded)
    """)
    assert proc.returncode == 0, proc.stderr
    assert "loaded: []" in proc.stdout


def test_every_command_imports_without_the_extra_and_prints_its_help(run_code):
    """The tools import the extra where they use it, so ``--help`` needs none of it."""
    commands = sorted(tools.COMMANDS) + ["tools.scenario_gen"]
    proc = run_code(f"""
        import contextlib, importlib, io
        for name in {commands!r}:
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                try:
                    importlib.import_module(name).main(["--help"])
                except SystemExit as exc:
                    assert exc.code == 0, (name, exc.code)
            assert out.getvalue().startswith("usage: python -m " + name), (name, out.getvalue()[:80])
        print("all", len({commands!r}))
    """)
    assert proc.returncode == 0, proc.stderr
    assert f"all {len(tools.COMMANDS) + 1}" in proc.stdout


def _tiny_campaign(root: Path) -> None:
    root.mkdir()
    with open(root / "summary.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["scenario", "method", "seed", "visible_s", "min_sep_m", "max_sep_m", "duration_s"])
        w.writerow(["urban1", "cro", 0, 98.0, 61.0, 400.0, 100.0])
        w.writerow(["urban1", "cro", 1, 95.0, 58.0, 420.0, 100.0])


@pytest.mark.parametrize("figures", [False, True])
def test_a_tool_works_without_the_extra_until_it_needs_it_and_then_says_what_to_install(tmp_path, no_extra,
                                                                                        figures):
    root = tmp_path / "exp"
    _tiny_campaign(root)
    proc = no_extra("-m", "tools.report", str(root), *([] if figures else ["--no-figures"]))
    if figures:
        assert proc.returncode == 1
        last = proc.stderr.strip().splitlines()[-1]
        assert last.startswith("python -m tools.report: error: the report's figures (or --no-figures) needs "
                               "matplotlib"), proc.stderr
        assert "pip install 'cotrack[tools]'" in last and "Traceback" not in proc.stderr
    else:
        assert proc.returncode == 0, proc.stderr
        assert "| Mean visibility time (s) | 96.5 |" in (root / "report" / "report.md").read_text(encoding="utf-8")


def test_a_campaign_without_progress_bar_needs_no_tqdm(tmp_path, run_code):
    proc = run_code(f"""
        from tools.campaigns.experiment import run_campaign
        from tools.extras import MissingExtraError

        summaries, failures = run_campaign([], {str(tmp_path / "a")!r}, progress=False)
        assert summaries == [] and failures == []
        try:
            run_campaign([], {str(tmp_path / "b")!r}, progress=True)
        except MissingExtraError as exc:
            print("refused:", exc)
    """)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "a" / "summary.csv").is_file()
    assert "refused: the progress bar (or --no-progress) needs tqdm" in proc.stdout
