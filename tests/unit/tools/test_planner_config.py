"""tools.planner_config: --set overrides on nested frozen config dataclasses."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from tools.cli import parse_set_args
from tools.closed_loop.planner_config import apply_overrides


@dataclass(frozen=True)
class _Opt:
    c1: float = 0.15
    pop_size: int = 100


@dataclass(frozen=True)
class _Cost:
    w_ac: float = 100.0
    visibility: str = "exact"


@dataclass(frozen=True)
class _Cfg:
    max_evals: int = 5000
    max_time_s: float | None = 0.8
    warm_start: bool = True
    cost: _Cost = field(default_factory=_Cost)
    optimizer: _Opt | None = field(default_factory=_Opt)


def test_dotted_unique_and_typed() -> None:
    cfg = apply_overrides(_Cfg(), parse_set_args(["cost.w_ac=50", "max_evals=2000", "warm_start=false",
                                                  "max_time_s=none", "visibility=raster"]), "cro")
    assert cfg.cost == _Cost(50.0, "raster") and cfg.max_evals == 2000 and type(cfg.max_evals) is int
    assert cfg.warm_start is False and cfg.max_time_s is None


def test_method_scoped_keys() -> None:
    sets = parse_set_args(["cro.c1=0.3", "ga.pop_size=50"])
    assert apply_overrides(_Cfg(), sets, "cro").optimizer == _Opt(0.3, 100)
    assert apply_overrides(_Cfg(), sets, "ga").optimizer == _Opt(0.15, 50)
    assert apply_overrides(_Cfg(), sets, "pso") == _Cfg()


@pytest.mark.parametrize("item, msg", [("nope=1", "unknown"), ("cost.nope=1", "unknown"),
                                        ("max_evals=abc", "cannot convert"), ("warm_start=maybe", "boolean")])
def test_bad_keys_and_values(item: str, msg: str) -> None:
    with pytest.raises(ValueError, match=msg):
        apply_overrides(_Cfg(), parse_set_args([item]), "cro")


def test_parse_set_args_needs_equals() -> None:
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_set_args(["c1"])
