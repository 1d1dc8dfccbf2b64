"""Where the ArduPlane SITL binary and its default parameter file come from.

The binary is looked for in this order (the first that is given wins; a given one that is not an
executable file is an error, not a reason to look further):

1. an explicit path (the launchers' ``--arduplane PATH``);
2. the environment variable ``ARDUPLANE``;
3. ``arduplane`` on the ``PATH``.

Its default parameter file (the ``plane`` model's controller gains, airspeed sensor, servo
ranges) is ``plane.parm`` next to the binary (how cotrack's shared build is laid out), else the
file of ArduPilot's own source tree when the binary is a build inside one
(``build/sitl/bin/arduplane``): ``Tools/autotest/models/plane.parm``, the file ArduPilot's
``Tools/autotest/pysim/vehicleinfo.py`` names for the ``plane`` frame, or
``Tools/autotest/default_params/plane.parm`` where older trees kept it; else an explicit
``--arduplane-defaults PATH``, which also wins over both when given. Without one the instances run
on the firmware's own defaults, which are not the gains the ``plane`` physics model was tuned
with: :func:`find_defaults` then says so in one warning.
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

__all__ = ["ENV_VAR", "ArduPlaneNotFoundError", "find_arduplane", "find_defaults"]

log = logging.getLogger(__name__)

#: The environment variable naming the binary.
ENV_VAR = "ARDUPLANE"
#: The program name looked up on the PATH.
PROGRAM = "arduplane"
#: The default parameter file's name.
DEFAULTS_NAME = "plane.parm"
#: Where an ArduPilot tree keeps ``plane.parm``, relative to the tree's root (newest first).
TREE_DEFAULTS = ("Tools/autotest/models/plane.parm", "Tools/autotest/default_params/plane.parm")
#: Where waf puts the SITL binary, relative to the tree's root.
TREE_BINARY = ("build", "sitl", "bin")


class ArduPlaneNotFoundError(FileNotFoundError):
    """No usable ArduPlane SITL binary (or defaults file); the message says where it looked."""


def _executable(path: Path) -> bool:
    return path.is_file() and os.access(path, os.X_OK)


def find_arduplane(explicit: str | os.PathLike[str] | None = None,
                   env: dict[str, str] | None = None) -> Path:
    """The ArduPlane SITL binary to run.

    Args:
        explicit: a path given on the command line (``--arduplane``); None to fall back.
        env: the environment to read ``ARDUPLANE`` and ``PATH`` from (default: ``os.environ``).

    Returns:
        The absolute path of an executable file.

    Raises:
        ArduPlaneNotFoundError: the chosen path is not an executable file, or none of the three
            places gave one; the message names all three.
    """
    env = dict(os.environ) if env is None else env
    where = f"--arduplane PATH, ${ENV_VAR}, or '{PROGRAM}' on the PATH"
    if explicit is not None and str(explicit) != "":
        path, source = Path(explicit), "--arduplane"
    elif env.get(ENV_VAR):
        path, source = Path(env[ENV_VAR]), f"${ENV_VAR}"
    else:
        found = shutil.which(PROGRAM, path=env.get("PATH", ""))
        if found is None:
            raise ArduPlaneNotFoundError(
                f"no ArduPlane SITL binary: give {where} (e.g. export {ENV_VAR}=/path/to/arduplane)")
        return Path(found).resolve()
    path = path.expanduser()
    if not _executable(path):
        what = "does not exist" if not path.exists() else "is not an executable file"
        raise ArduPlaneNotFoundError(f"ArduPlane SITL binary {path} (from {source}) {what}; "
                                     f"the binary comes from {where}")
    return path.resolve()


def find_defaults(binary: str | os.PathLike[str],
                  explicit: str | os.PathLike[str] | None = None) -> Path | None:
    """The ``plane`` model's default parameter file for ``binary``, or None (with a warning).

    Args:
        binary: the ArduPlane SITL binary (see :func:`find_arduplane`).
        explicit: a path given on the command line (``--arduplane-defaults``); it must exist.

    Raises:
        ArduPlaneNotFoundError: ``explicit`` is given and is not a file.
    """
    if explicit is not None and str(explicit) != "":
        path = Path(explicit).expanduser()
        if not path.is_file():
            raise ArduPlaneNotFoundError(f"ArduPlane defaults file {path} (from --arduplane-defaults) "
                                         "is not a file")
        return path.resolve()
    binary = Path(binary).resolve()
    candidates = [binary.with_name(DEFAULTS_NAME)]
    if binary.parent.parts[-3:] == TREE_BINARY:  # <tree>/build/sitl/bin/arduplane
        tree = binary.parents[3]
        candidates += [tree / rel for rel in TREE_DEFAULTS]
    for cand in candidates:
        if cand.is_file():
            return cand
    log.warning("no %s found for %s (looked at %s; give --arduplane-defaults PATH): the instances run "
                "on the firmware's default controller gains, not the ones the plane model was tuned with",
                DEFAULTS_NAME, binary, ", ".join(str(c) for c in candidates))
    return None
