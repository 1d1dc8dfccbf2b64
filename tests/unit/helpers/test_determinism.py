"""tests.helpers.determinism: the checker finds every kind of difference and names where it is."""

from __future__ import annotations

import asyncio
import itertools
from dataclasses import dataclass

import numpy as np
import pytest

from tests.helpers.determinism import (
    assert_differ,
    assert_identical,
    assert_same_outcome,
    assert_same_runs,
    assert_same_runs_async,
    check_seed_determinism,
    csv_rows,
    differences,
    fields,
    file_bytes,
    identical,
)


@dataclass(frozen=True)
class _Result:
    x: np.ndarray
    fun: float
    info: dict
    elapsed_s: float = 0.0


def _result(**kw) -> _Result:
    base = {"x": np.array([1.0, -2.0, np.nan]), "fun": 0.5, "info": {"reactions": {"wall": 3}, "log": [(1, "a")]}}
    base.update(kw)
    return _Result(**base)


def test_equal_nested_outcomes_are_identical_nan_included() -> None:
    assert identical(_result(), _result())
    assert identical({"rows": [{"t": "1.0"}], "b": b"x\ny"}, {"rows": [{"t": "1.0"}], "b": b"x\ny"})
    assert identical(float("nan"), np.float64("nan")) and identical(3, np.int64(3))


@pytest.mark.parametrize(("other", "where"), [
    (_result(x=np.array([1.0, -2.0, 0.0])), ".x: 1 of 3 elements differ, first at [2]"),
    (_result(x=np.array([1.0, -2.0])), ".x: shape (3,) != (2,)"),
    (_result(x=np.array([1.0, -2.0, np.nan], dtype=np.float32)), ".x: dtype float64 != float32"),
    (_result(fun=0.5000000000000001), ".fun: 0.5 != 0.5000000000000001"),
    (_result(info={"reactions": {"wall": 4}, "log": [(1, "a")]}), ".info['reactions']['wall']: 3 != 4"),
    (_result(info={"reactions": {}, "log": [(1, "a")]}), "keys only in the first ['wall']"),
    (_result(info={"reactions": {"wall": 3}, "log": [[1, "a"]]}), ".info['log'][0]: tuple != list"),
    (_result(info={"reactions": {"wall": 3}, "log": [(1, "b")]}), ".info['log'][0][1]: line 1: 'a' != 'b'"),
])
def test_every_kind_of_difference_is_found_and_located(other: _Result, where: str) -> None:
    diffs = differences(_result(), other, "run 2")
    assert len(diffs) == 1 and diffs[0].startswith("run 2") and where in diffs[0], diffs
    with pytest.raises(AssertionError, match="run 2 is not identical"):
        assert_identical(_result(), other, what="run 2")


def test_signed_zeros_and_bools_are_not_numbers_alike() -> None:
    assert not identical(0.0, -0.0)
    assert not identical(np.array([0.0]), np.array([-0.0]))
    assert not identical(True, 1)
    assert differences(b"a,b\n1,2\n", b"a,b\n1,3\n") == ["outcome: 8 bytes != 8 bytes, line 2: '1,2' != '1,3'"]


def test_same_runs_catches_a_run_that_is_not_repeatable() -> None:
    counter = itertools.count()
    with pytest.raises(AssertionError, match=r"run 2 is not identical.*\n  run 2\.fun: 0\.0 != 1\.0"):
        assert_same_runs(lambda: _result(fun=float(next(counter))))
    # a key leaves out what may differ (a wall time), and the outcomes come back
    outs = assert_same_runs(lambda: _result(elapsed_s=float(next(counter))), runs=3, key=fields("x", "fun"))
    assert len(outs) == 3 and outs[0].elapsed_s != outs[2].elapsed_s
    with pytest.raises(ValueError):
        assert_same_runs(_result, runs=1)


def test_same_runs_of_a_coroutine() -> None:
    async def run() -> list[int]:
        await asyncio.sleep(0)
        return [1, 2]

    async def drifting(state: list[int]) -> list[int]:
        state.append(0)
        return list(state)

    assert asyncio.run(assert_same_runs_async(run)) == [[1, 2], [1, 2]]
    with pytest.raises(AssertionError, match="length 1 != 2"):
        asyncio.run(assert_same_runs_async(lambda s=[]: drifting(s)))  # noqa: B008 - shared on purpose


def test_same_outcome_names_the_route_that_differs() -> None:
    a, b = assert_same_outcome(lambda: [1.0], lambda: [1.0], names=("serial", "pool"))
    assert a == b == [1.0]
    with pytest.raises(AssertionError, match="dask is not identical"):
        assert_same_outcome(lambda: [1.0], lambda: [1.0], lambda: [2.0], names=("serial", "pool", "dask"))
    with pytest.raises(ValueError):
        assert_same_outcome(lambda: 1, names=("one",))


def test_seed_determinism_needs_equal_runs_and_a_seed_that_matters() -> None:
    def run(seed: int) -> np.ndarray:
        return np.random.default_rng(seed).normal(size=5)

    runs = check_seed_determinism(run, 3, other_seed=4, not_even_close=True)
    assert len(runs.same) == 2 and runs.other is not None
    with pytest.raises(AssertionError, match="the seed changes nothing"):
        check_seed_determinism(lambda seed: np.zeros(3), 3, other_seed=4)
    with pytest.raises(AssertionError, match="barely matters"):
        check_seed_determinism(lambda seed: np.full(3, 1.0 + seed * 1e-12), 3, other_seed=4, not_even_close=True)
    unseeded = np.random.default_rng()
    with pytest.raises(AssertionError, match="run 2 is not identical"):
        check_seed_determinism(lambda seed: unseeded.normal(size=2), 3)
    # the part that must differ can be another than the part that must repeat
    check_seed_determinism(lambda seed: {"fleet": np.ones(2), "target": run(seed)}, 1, other_seed=2,
                           differ_key=lambda o: o["target"])
    with pytest.raises(AssertionError):
        assert_differ({"fleet": np.ones(2)}, {"fleet": np.ones(2)})


def test_csv_rows_and_file_bytes(tmp_path) -> None:
    (tmp_path / "a.csv").write_text("t,x\n1.0,2\n", encoding="utf-8")
    (tmp_path / "a_decisions.csv").write_text("t,solve_ms\n1.0,3.2\n", encoding="utf-8")
    assert csv_rows(tmp_path / "a.csv") == [{"t": "1.0", "x": "2"}]
    got = file_bytes(tmp_path, "*.csv", skip=lambda n: n.endswith("_decisions.csv"))
    assert got == {"a.csv": b"t,x\n1.0,2\n"}
    assert file_bytes(tmp_path, names=["a_decisions.csv"]) == {"a_decisions.csv": b"t,solve_ms\n1.0,3.2\n"}
    with pytest.raises(FileNotFoundError):
        file_bytes(tmp_path, names=["missing.csv"])
