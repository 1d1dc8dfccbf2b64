"""Finding the ArduPlane SITL binary and its default parameters (tools.ardupilot.binary)."""

from __future__ import annotations

import logging
import os

import pytest

from tools.ardupilot.binary import ArduPlaneNotFoundError, find_arduplane, find_defaults


def _exe(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n")
    path.chmod(0o755)
    return path


def test_explicit_then_environment_then_path(tmp_path):
    a, b, c = _exe(tmp_path / "a" / "arduplane"), _exe(tmp_path / "b" / "arduplane"), _exe(tmp_path / "c" / "arduplane")
    env = {"ARDUPLANE": str(b), "PATH": str(c.parent)}
    assert find_arduplane(a, env=env) == a.resolve()
    assert find_arduplane(None, env=env) == b.resolve()
    assert find_arduplane(None, env={"PATH": str(c.parent)}) == c.resolve()


def test_none_found_names_all_three_places(tmp_path):
    with pytest.raises(ArduPlaneNotFoundError) as exc:
        find_arduplane(None, env={"PATH": str(tmp_path)})
    msg = str(exc.value)
    assert "--arduplane" in msg and "$ARDUPLANE" in msg and "PATH" in msg


def test_a_given_path_that_is_not_executable_is_an_error_not_a_fallback(tmp_path):
    good = _exe(tmp_path / "bin" / "arduplane")
    plain = tmp_path / "plain"
    plain.write_text("x")
    env = {"PATH": str(good.parent)}
    with pytest.raises(ArduPlaneNotFoundError, match="is not an executable file"):
        find_arduplane(plain, env=env)
    with pytest.raises(ArduPlaneNotFoundError, match=r"does not exist.*\$ARDUPLANE"):
        find_arduplane(None, env={**env, "ARDUPLANE": str(tmp_path / "missing")})


def test_defaults_next_to_the_binary(tmp_path):
    binary = _exe(tmp_path / "arduplane")
    (tmp_path / "plane.parm").write_text("X 1\n")
    assert find_defaults(binary) == (tmp_path / "plane.parm").resolve()


@pytest.mark.parametrize("rel", ["Tools/autotest/models/plane.parm", "Tools/autotest/default_params/plane.parm"])
def test_defaults_in_an_ardupilot_tree(tmp_path, rel):
    binary = _exe(tmp_path / "ardupilot" / "build" / "sitl" / "bin" / "arduplane")
    parm = tmp_path / "ardupilot" / rel
    parm.parent.mkdir(parents=True)
    parm.write_text("X 1\n")
    assert find_defaults(binary) == parm.resolve()


def test_the_newer_tree_layout_wins(tmp_path):
    binary = _exe(tmp_path / "build" / "sitl" / "bin" / "arduplane")
    for rel in ("Tools/autotest/models/plane.parm", "Tools/autotest/default_params/plane.parm"):
        (tmp_path / rel).parent.mkdir(parents=True)
        (tmp_path / rel).write_text("X 1\n")
    assert find_defaults(binary) == (tmp_path / "Tools/autotest/models/plane.parm").resolve()


def test_explicit_defaults_and_a_missing_one(tmp_path):
    binary = _exe(tmp_path / "arduplane")
    (tmp_path / "plane.parm").write_text("X 1\n")
    mine = tmp_path / "mine.parm"
    mine.write_text("Y 2\n")
    assert find_defaults(binary, mine) == mine.resolve()
    with pytest.raises(ArduPlaneNotFoundError, match="--arduplane-defaults"):
        find_defaults(binary, tmp_path / "nope.parm")


def test_no_defaults_is_a_warning_and_none(tmp_path, caplog):
    binary = _exe(tmp_path / "x" / "arduplane")
    with caplog.at_level(logging.WARNING, logger="tools.ardupilot.binary"):
        assert find_defaults(binary) is None
    assert len(caplog.records) == 1 and "controller gains" in caplog.records[0].getMessage()


def test_the_real_environment_is_the_default(tmp_path, monkeypatch):
    binary = _exe(tmp_path / "arduplane")
    monkeypatch.setenv("ARDUPLANE", str(binary))
    assert find_arduplane() == binary.resolve()
    assert os.access(find_arduplane(), os.X_OK)
