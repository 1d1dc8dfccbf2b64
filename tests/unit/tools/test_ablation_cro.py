"""tools.ablation_cro: the scores (normalised gap, rank, evaluations to 1 %) and the variant parser."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tools.campaigns.ablation_cro import _parse_extra, default_variants, markdown, summarise


def _row(variant: str, rep: int, hist: list[tuple[int, float]]) -> dict:
    h = np.array(hist, dtype=float)
    return {"scenario": "s", "seed": 0, "t": 10.0, "variant": variant, "rep": rep,
            "final": float(h[-1, 1]), "nfev": int(h[-1, 0]), "hist": h, "solve_ms": 1.0}


def test_gap_rank_and_evals_to_one_percent() -> None:
    rows = [
        _row("random", 0, [(100, 10.0), (200, 10.0)]),
        _row("random", 1, [(100, 12.0), (200, 8.0)]),  # mean final 9 -> D = 9 - 0 = 9
        _row("ga", 0, [(100, 10.0), (200, 0.0)]),  # the best of all
        _row("ga", 1, [(100, 4.5), (200, 4.5)]),
        _row("cro", 0, [(100, 10.0), (150, 4.55), (200, 4.5)]),  # within 0.09 of 4.5 at 150
        _row("cro", 1, [(100, 12.0), (200, 9.0)]),
    ]
    rows, table, grid = summarise(rows, 200)
    by = {(r["variant"], r["rep"]): r for r in rows}
    assert by[("ga", 0)]["gap"] == 0.0 and by[("ga", 1)]["gap"] == pytest.approx(0.5)
    assert by[("cro", 0)]["gap"] == pytest.approx(0.5) and by[("cro", 0)]["n_1pct"] == 150
    assert by[("random", 1)]["gap"] == pytest.approx(8.0 / 9.0)
    # rank within a rep: rep 1 finals random 8, ga 4.5, cro 9
    assert (by[("ga", 1)]["rank"], by[("random", 1)]["rank"], by[("cro", 1)]["rank"]) == (1.0, 2.0, 3.0)
    assert by[("ga", 0)]["rank"] == 1.0 and by[("cro", 0)]["rank"] == 2.0  # ties share the mean rank
    assert list(grid) == [100, 200] and by[("cro", 0)]["curve_gap"][0] == pytest.approx(10.0 / 9.0)
    t = {(x["variant"], x["scenario"]): x for x in table}
    assert t[("cro", "all")]["gap_mean"] == pytest.approx((0.5 + 1.0) / 2)
    assert "| cro |" in markdown(table) and math.isnan(t[("ga", "all")]["pop_final"])


def test_variants_and_extra_parser() -> None:
    labels = [v[0] for v in default_variants()]
    assert labels[0] == "cro" and {"cro-u100", "cro-nowarm", "cro-nosyn", "cro-c1=0.05"} <= set(labels)
    assert _parse_extra("a=energy_unit=100,c1=0.3") == ("a", {"cfg": {"energy_unit": 100.0, "c1": 0.3}, "warm": True})
    assert _parse_extra("b=cost_scale=10,warm=0")[1] == {"cfg": {}, "warm": False, "scale": 10.0}
    with pytest.raises(ValueError):
        _parse_extra("c1=0.3=energy_unit=2")  # the label may not contain '='
    with pytest.raises(ValueError):
        _parse_extra("nothing=")
