"""Python processes without cotrack's optional 'tools' extra (matplotlib, tqdm, Dask).

:func:`without_extra_env` writes a ``sitecustomize`` that installs a ``sys.meta_path`` finder
refusing those packages, and returns an environment putting it first on ``PYTHONPATH``: every
Python process started with it, and every child it starts, then fails to import them, as after
``pip install -e .`` without the extra.
"""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

from tests.helpers.paths import REPO

#: The packages of the 'tools' extra (``distributed`` is Dask's cluster package).
EXTRA = ("matplotlib", "tqdm", "dask", "distributed")

BLOCKER = textwrap.dedent(f"""
    import importlib.abc, sys

    class _NoExtra(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.partition(".")[0] in {EXTRA!r}:
                raise ImportError(f"{{name}} is not installed (the 'tools' extra is blocked)")
            return None

    sys.meta_path.insert(0, _NoExtra())
""")


def without_extra_env(site_dir: Path) -> dict[str, str]:
    """An environment whose Python processes (and their children) cannot import the extra."""
    site_dir.mkdir(parents=True, exist_ok=True)
    (site_dir / "sitecustomize.py").write_text(BLOCKER, encoding="utf-8")
    path = os.pathsep.join([str(site_dir), str(REPO), os.environ.get("PYTHONPATH", "")])
    return dict(os.environ, PYTHONPATH=path.rstrip(os.pathsep), MAVLINK20="1")
