"""cotrack's tools: experiments, the benchmark, reports, speed benchmarks and the demo launcher.

Rooms:

- :mod:`tools.closed_loop`: the in-process closed loop (the simulator's world and the planner in
  one process, no sockets), the library every campaign runs on;
- :mod:`tools.campaigns`: experiments, the hard-city benchmark, late starts, live campaigns, link
  sweeps, the CRO ablation;
- :mod:`tools.reports`: tables, figures and analyses of campaign output directories;
- :mod:`tools.bench`: speed benchmarks (planner, live loop, simulator, estimators);
- :mod:`tools.demo` (the launcher behind ``gcs-planner demo``), :mod:`tools.scenario_gen`;
- :mod:`tools.cli` (what every command's command line shares), :mod:`tools.ports` (free
  loopback ports), :mod:`tools.extras` (the optional ``tools`` extra: figures, progress bars,
  Dask, imported where they are used).

The commands keep the names the README and the docs give them: ``python -m tools.experiment``
runs :mod:`tools.campaigns.experiment`, and ``import tools.experiment`` is that module.
:data:`COMMANDS` is the one table of those names, served by a finder installed here.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import types
from collections.abc import Sequence

__all__ = ["COMMANDS"]

#: ``python -m tools.NAME`` -> the module that runs it.
COMMANDS: dict[str, str] = {
    "tools.experiment": "tools.campaigns.experiment",
    "tools.benchmark": "tools.campaigns.benchmark",
    "tools.late_start": "tools.campaigns.late_start",
    "tools.live_campaign": "tools.campaigns.live_campaign",
    "tools.link_sweep": "tools.campaigns.link_sweep",
    "tools.ablation_cro": "tools.campaigns.ablation_cro",
    "tools.report": "tools.reports.report",
    "tools.loss_analysis": "tools.reports.loss_analysis",
    "tools.bench_planner": "tools.bench.planner",
    "tools.bench_live": "tools.bench.live",
    "tools.bench_sim": "tools.bench.sim",
    "tools.bench_estimator": "tools.bench.estimator",
    "tools.bench_belief": "tools.bench.belief",
}


class _CommandLoader(importlib.abc.Loader):
    """Loads a command name as the module it names (one module object under both names)."""

    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType | None:
        return None  # a placeholder; exec_module swaps in the real module

    def exec_module(self, module: types.ModuleType) -> None:
        # importlib returns whatever sys.modules holds under the name after exec_module
        sys.modules[module.__name__] = importlib.import_module(self.target)

    def get_code(self, fullname: str) -> types.CodeType | None:
        """``python -m tools.NAME`` (runpy) runs the target's code as ``__main__``."""
        spec = importlib.util.find_spec(self.target)
        assert spec is not None and isinstance(spec.loader, importlib.abc.InspectLoader)
        return spec.loader.get_code(self.target)


class _CommandFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: types.ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        new = COMMANDS.get(fullname)
        if new is None:
            return None
        real = importlib.util.find_spec(new)
        return importlib.util.spec_from_loader(fullname, _CommandLoader(new),
                                               origin=real.origin if real is not None else None)


if not any(isinstance(f, _CommandFinder) for f in sys.meta_path):
    sys.meta_path.append(_CommandFinder())
