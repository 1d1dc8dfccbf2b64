"""An experiment directory as data: the ``summary.csv`` rows, the run files and the scenarios.

Shared by the report's tables (:mod:`tools.report`) and figures (:mod:`tools.reports.report_figures`),
which both import it (and not each other). Reads what ``python -m tools.experiment`` wrote.
The scenarios (truth sections included) are loaded here for drawing the world after the
fact; nothing here feeds a planner.
"""

from __future__ import annotations

import csv
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim_vehicle.scenario import BUILTIN_SCENARIOS, Scenario, load_scenario

__all__ = [
    "METHOD_LABEL",
    "METHOD_ORDER",
    "Campaign",
    "RunRow",
    "decision_times_ms",
    "label",
    "load_campaign",
    "min_sep_limit",
    "order_methods",
    "read_csv_columns",
]

log = logging.getLogger(__name__)

#: Preferred method order in tables and figures; other methods follow alphabetically.
METHOD_ORDER = ("cro", "ga", "pso", "cmaes", "lgvf")
METHOD_LABEL = {"cro": "CRO", "ga": "GA", "pso": "PSO", "cmaes": "CMA-ES", "lgvf": "LGVF"}


def label(method: str) -> str:
    """The display name of a method (``cmaes`` -> ``CMA-ES``; unknown names unchanged)."""
    return METHOD_LABEL.get(method, method)


@dataclass
class RunRow:
    """One ``summary.csv`` row (numbers parsed; unknown extras kept as text)."""

    scenario: str
    method: str
    seed: int
    values: dict[str, float]

    def __getitem__(self, key: str) -> float:
        return self.values.get(key, math.nan)

    @property
    def name(self) -> str:
        """``<scenario>_<method>_seed<k>``: the stem of the run's files under ``runs/``."""
        return f"{self.scenario}_{self.method}_seed{self.seed}"


@dataclass
class Campaign:
    """An experiment directory, loaded: its summary rows, scenarios and methods (report order).

    The scenario files are loaded on first use (:meth:`scenario`) and kept.
    """

    root: Path
    rows: list[RunRow]
    scenarios: list[str] = field(default_factory=list)
    methods: list[str] = field(default_factory=list)
    _scenarios: dict[str, Scenario | None] = field(default_factory=dict, repr=False)

    def runs(self, scenario: str, method: str) -> list[RunRow]:
        """The runs of one scenario and method, by seed."""
        return sorted((r for r in self.rows if r.scenario == scenario and r.method == method), key=lambda r: r.seed)

    def truth_path(self, run: RunRow) -> Path:
        """The run's truth log (``runs/<name>.csv``)."""
        return self.root / "runs" / f"{run.name}.csv"

    def decisions_path(self, run: RunRow) -> Path:
        """The run's decision log (``runs/<name>_decisions.csv``; may be absent)."""
        return self.root / "runs" / f"{run.name}_decisions.csv"

    def scenario(self, name: str) -> Scenario | None:
        """The scenario saved with the campaign (``scenarios/<name>.toml``), else a built-in."""
        if name not in self._scenarios:
            path = self.root / "scenarios" / f"{name}.toml"
            sc = None
            try:
                if path.is_file():
                    sc = load_scenario(path)
                elif name in BUILTIN_SCENARIOS:
                    sc = load_scenario(name)
            except ValueError as exc:
                log.warning("cannot load scenario %s: %s", name, exc)
            self._scenarios[name] = sc
        return self._scenarios[name]

    def representative(self, scenario: str, method: str) -> RunRow | None:
        """The run whose visibility is closest to the method's median (lowest seed on ties)."""
        runs = self.runs(scenario, method)
        if not runs:
            return None
        vis = np.array([r["visible_s"] for r in runs])
        med = float(np.median(vis))
        return min(runs, key=lambda r: (abs(r["visible_s"] - med), r.seed))


def _num(text: str) -> float:
    """A CSV cell as a float (NaN if blank or not a number)."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def order_methods(methods: Sequence[str]) -> list[str]:
    """``methods`` in :data:`METHOD_ORDER`, the others after them alphabetically."""
    known = [m for m in METHOD_ORDER if m in methods]
    return known + sorted(m for m in set(methods) if m not in METHOD_ORDER)


def load_campaign(root: str | Path) -> Campaign:
    """Load ``root/summary.csv``; a clear error if it is missing or lacks the contract columns."""
    root = Path(root)
    path = root / "summary.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no summary.csv (run python -m tools.experiment first)")
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        need = {"scenario", "method", "seed", "visible_s", "min_sep_m", "max_sep_m"}
        missing = need - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f"{path}: missing columns {sorted(missing)}")
        rows = []
        for rec in reader:
            vals = {k: _num(v) for k, v in rec.items() if k not in ("scenario", "method", "seed")}
            rows.append(RunRow(rec["scenario"], rec["method"], int(rec["seed"]), vals))
    scenarios = list(dict.fromkeys(r.scenario for r in rows))
    methods = order_methods(list(dict.fromkeys(r.method for r in rows)))
    return Campaign(root, rows, scenarios, methods)


def read_csv_columns(path: Path) -> dict[str, np.ndarray]:
    """A numeric CSV as {column: float array} (blank cells -> NaN)."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        data = [row for row in reader if row]
    cols: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        cols[name] = np.array([_num(r[j]) if j < len(r) else math.nan for r in data], dtype=float)
    return cols


def min_sep_limit(camp: Campaign, scenario: str) -> float:
    """The scenario's ``vehicle.min_separation_m`` (50 m if the scenario cannot be loaded)."""
    sc = camp.scenario(scenario)
    return 50.0 if sc is None else float(sc.vehicle.min_separation_m)


def decision_times_ms(camp: Campaign, scenario: str, method: str) -> np.ndarray:
    """Every decision's wall time (ms) over the method's runs on the scenario."""
    out = []
    for r in camp.runs(scenario, method):
        p = camp.decisions_path(r)
        if p.is_file():
            out.append(read_csv_columns(p).get("solve_ms", np.array([])))
    return np.concatenate(out) if out else np.array([])
