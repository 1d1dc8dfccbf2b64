"""The optional ``tools`` extra: figures (matplotlib), progress bars (tqdm), clusters (Dask).

``pip install -e .`` installs what the ground station, the simulator and the demo launcher need;
plotting, progress bars and Dask are only used by some tools, so they are an optional extra
(``pip install 'cotrack[tools]'``; the ``test`` extra includes it). A tool imports them through
:func:`require` (or :func:`pyplot`) at the point of use, so everything else in it (``--help``,
tables, ``--no-figures``, ``--no-progress``) works without the extra, and a missing package is
an error that says what to install instead of a bare ``ModuleNotFoundError``.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

__all__ = ["INSTALL_HINT", "MissingExtraError", "pyplot", "require"]

#: What to run to get the extra.
INSTALL_HINT = "pip install 'cotrack[tools]'"


class MissingExtraError(ImportError):
    """A package of the optional ``tools`` extra is not installed; the message says what to install."""


def require(module: str, purpose: str) -> ModuleType:
    """Import ``module`` (e.g. ``"tqdm"``, ``"dask.distributed"``) for ``purpose``.

    Args:
        module: the module to import.
        purpose: what needs it, for the message (e.g. "the progress bar (or --no-progress)").

    Raises:
        MissingExtraError: the module (or its package) is not installed.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(f"{purpose} needs {module.partition('.')[0]}, which is in cotrack's "
                                f"optional 'tools' extra: {INSTALL_HINT}") from exc


def pyplot(purpose: str = "figures") -> Any:
    """``matplotlib.pyplot`` on the file-only Agg backend (no display needed), for ``purpose``.

    Raises:
        MissingExtraError: matplotlib is not installed.
    """
    matplotlib = require("matplotlib", purpose)
    matplotlib.use("Agg")
    return require("matplotlib.pyplot", purpose)
