"""``python -m tools.ardupilot``: its help and the arguments it refuses before starting anything.

Signals, output lines and exit statuses of a running launcher: tests/integration/test_arduplane_sitl.py.
"""

from __future__ import annotations

import pytest

from tests.helpers.arduplane import write_standin
from tools.ardupilot.__main__ import EXIT_USAGE, main


def test_help_is_plain(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "usage:" in out and "``" not in out and ":mod:" not in out


@pytest.mark.parametrize(("args", "match"), [
    (["--count", "0"], "--count"),
    (["--speedup", "0"], "--speedup"),
    (["--scenario", "no/such.toml"], "no such scenario"),
    (["--first-instance", "-1"], "--first-instance"),
])
def test_bad_arguments_are_one_line_and_status_2(args, match, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ARDUPLANE", str(write_standin(tmp_path / "arduplane")))
    assert main([*args, "--run-dir", str(tmp_path / "run")]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]
    assert not (tmp_path / "run").exists()


def test_no_binary_says_where_it_looked(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("ARDUPLANE", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    assert main(["--run-dir", str(tmp_path / "run")]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "--arduplane" in err and "$ARDUPLANE" in err and "PATH" in err
    assert not (tmp_path / "run").exists()
