"""The one determinism checker every determinism test uses (after Gymnasium's env_checker).

cotrack promises bit-identical runs: the same seed gives the same run, the compiled CRO engine
gives what the Python engine gives, a process pool or Dask gives what a serial run gives, and a
lockstep run does not depend on its pace. Each such test reduces a run to an *outcome* (a
result object, a dict of arrays, CSV rows, file bytes) and hands the runs to this module:

- :func:`assert_same_runs` runs one recipe several times (the same seed each time);
- :func:`assert_same_outcome` runs different routes to one result (engines, pool vs serial,
  two speed-ups) and compares each with the first;
- :func:`check_seed_determinism` is the usual pair of both for a seeded run: ``run(seed)``
  twice must be identical, ``run(other_seed)`` must differ (Gymnasium's
  ``check_reset_seed_determinism`` in one call);
- :func:`assert_identical` / :func:`differences` compare two outcomes *exactly*, and
  :func:`assert_differ` is the different-seeds-differ check.

Exact means: numpy arrays of the same shape and dtype whose values are equal element by
element (NaN matches NaN at the same place, and 0.0 does not match -0.0: the sign of zero is
part of a bit-identical run); numbers equal by value (NaN matches NaN, signed zeros differ);
dataclasses of the same type compared field by field; mappings with the same keys; lists and
tuples (not one for the other) element by element; bytes and str exactly, a failure naming
the first differing line. A failure lists where the outcomes differ (``run 2.x[3]: ...``), so
a broken determinism test says what changed, not only that something did.

Outcome helpers: :func:`fields` (a projection of named attributes, for results that also
carry wall times), :func:`csv_rows` (a CSV file as a list of row dicts) and
:func:`file_bytes` (the files of a run directory by name).
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Awaitable, Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

import numpy as np

__all__ = [
    "SeededRuns",
    "assert_differ",
    "assert_identical",
    "assert_same_outcome",
    "assert_same_runs",
    "assert_same_runs_async",
    "check_seed_determinism",
    "csv_rows",
    "differences",
    "fields",
    "file_bytes",
    "identical",
]

T = TypeVar("T")

#: At most this many differences are listed in a failure message.
MAX_LISTED = 12


# ---------------------------------------------------------------------- exact comparison


def _same_float(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool | np.bool_)


def _first_line_difference(a: str, b: str) -> str:
    la, lb = a.splitlines(), b.splitlines()
    for k, (x, y) in enumerate(zip(la, lb)):
        if x != y:
            return f"line {k + 1}: {x[:160]!r} != {y[:160]!r}"
    return f"{len(la)} lines != {len(lb)} lines" if len(la) != len(lb) else "same lines, other line ends"


def _array_differences(a: np.ndarray, b: np.ndarray, where: str) -> list[str]:
    if a.shape != b.shape:
        return [f"{where}: shape {a.shape} != {b.shape}"]
    if a.dtype != b.dtype:
        return [f"{where}: dtype {a.dtype} != {b.dtype}"]
    if a.dtype.kind in "fc":
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        if a.dtype.kind == "f":
            same &= np.signbit(a) == np.signbit(b)
    elif a.dtype.kind == "O":
        return [f"{where}{list(i)}: {x!r} != {y!r}" for i, (x, y) in
                zip(np.ndindex(a.shape), zip(a.ravel(), b.ravel())) if not identical(x, y)][:MAX_LISTED]
    else:
        same = a == b
    if bool(np.all(same)):
        return []
    bad = np.argwhere(~same)
    first = tuple(int(i) for i in bad[0])
    return [f"{where}: {len(bad)} of {a.size} elements differ, first at {list(first)}: "
            f"{a[first].item()!r} != {b[first].item()!r}"]


def differences(a: Any, b: Any, where: str = "") -> list[str]:
    """Every place (as a path such as ``.x[3]`` or ``['pos']``) where two outcomes differ.

    Args:
        a: one outcome (nested dataclasses, mappings, lists, tuples, arrays, numbers, text).
        b: the outcome it must equal exactly (the module docstring says what exactly means).
        where: the path prefix used in the messages.

    Returns:
        One line per difference, empty when the outcomes are identical.
    """
    label = where or "outcome"
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return [f"{label}: {type(a).__name__} != {type(b).__name__}"]
        return _array_differences(a, b, label)
    if _is_number(a) and _is_number(b):
        if isinstance(a, float | np.floating) or isinstance(b, float | np.floating):
            return [] if _same_float(float(a), float(b)) else [f"{label}: {a!r} != {b!r}"]
        return [] if int(a) == int(b) else [f"{label}: {a!r} != {b!r}"]
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            return [f"{label}: {type(a).__name__} != {type(b).__name__}"]
        out: list[str] = []
        for f in dataclasses.fields(a):
            out += differences(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
        return out
    if isinstance(a, Mapping):
        if not isinstance(b, Mapping):
            return [f"{label}: {type(a).__name__} != {type(b).__name__}"]
        out = []
        if a.keys() != b.keys():
            only_a = ", ".join(sorted(map(repr, a.keys() - b.keys())))
            only_b = ", ".join(sorted(map(repr, b.keys() - a.keys())))
            out.append(f"{label}: keys only in the first [{only_a}], only in the second [{only_b}]")
        for k in a:
            if k in b:
                out += differences(a[k], b[k], f"{where}[{k!r}]")
        return out
    if isinstance(a, list | tuple):
        if type(a) is not type(b):
            return [f"{label}: {type(a).__name__} != {type(b).__name__}"]
        out = [f"{label}: length {len(a)} != {len(b)}"] if len(a) != len(b) else []
        for k, (x, y) in enumerate(zip(a, b)):
            out += differences(x, y, f"{where}[{k}]")
        return out
    if isinstance(a, bytes | bytearray) and isinstance(b, bytes | bytearray):
        if a == b:
            return []
        return [f"{label}: {len(a)} bytes != {len(b)} bytes, "
                + _first_line_difference(bytes(a).decode("utf-8", "replace"), bytes(b).decode("utf-8", "replace"))]
    if isinstance(a, str) and isinstance(b, str):
        return [] if a == b else [f"{label}: " + _first_line_difference(a, b)]
    if type(a) is not type(b):
        return [f"{label}: {type(a).__name__} {a!r} != {type(b).__name__} {b!r}"]
    return [] if a == b else [f"{label}: {a!r} != {b!r}"]


def identical(a: Any, b: Any) -> bool:
    """True when two outcomes are exactly equal (see :func:`differences`)."""
    return not differences(a, b)


def assert_identical(a: Any, b: Any, *, what: str = "outcome") -> None:
    """Fail, listing where, unless ``a`` and ``b`` are exactly equal.

    Args:
        a: the reference outcome.
        b: the outcome that must equal it.
        what: the name of ``b`` in the failure message (e.g. ``"run 2"``, ``"pool"``).
    """
    diffs = differences(a, b, what)
    if diffs:
        listed = "\n  ".join(diffs[:MAX_LISTED])
        more = f"\n  ... and {len(diffs) - MAX_LISTED} more" if len(diffs) > MAX_LISTED else ""
        raise AssertionError(f"{what} is not identical to the reference:\n  {listed}{more}")


def assert_differ(a: Any, b: Any, *, key: Callable[[Any], Any] | None = None,
                  not_even_close: bool = False, what: str = "the other seed's run") -> None:
    """The different-seeds-differ check: ``key(a)`` and ``key(b)`` must not be identical.

    Args:
        a: the reference outcome.
        b: the outcome of another seed.
        key: what must differ (default: the whole outcome).
        not_even_close: also fail when the two are equal within ``numpy.allclose``'s default
            tolerances (the seed must change the values, not only their last bits).
        what: the name of ``b`` in the failure message.
    """
    ka, kb = (a, b) if key is None else (key(a), key(b))
    if identical(ka, kb):
        raise AssertionError(f"{what} is identical to the reference: the seed changes nothing")
    if not_even_close and np.allclose(np.asarray(ka, dtype=float), np.asarray(kb, dtype=float)):
        raise AssertionError(f"{what} is within allclose of the reference: the seed barely matters")


# ---------------------------------------------------------------------- running


def _compare_all(outcomes: Sequence[Any], key: Callable[[Any], Any] | None, names: Sequence[str]) -> None:
    ref = outcomes[0] if key is None else key(outcomes[0])
    for name, out in zip(names[1:], outcomes[1:]):
        assert_identical(ref, out if key is None else key(out), what=name)


def assert_same_runs(make: Callable[[], T], *, runs: int = 2, key: Callable[[T], Any] | None = None) -> list[T]:
    """Run ``make()`` ``runs`` times; every outcome must be identical to the first.

    Args:
        make: builds everything it needs (a fresh generator from a fixed seed, a fresh world)
            and returns the run's outcome.
        runs: how many times (at least 2).
        key: the part of the outcome that must be identical (default: all of it); use
            :func:`fields` to leave out wall times.

    Returns:
        The outcomes, for further checks (that the run did something, for example).
    """
    if runs < 2:
        raise ValueError("a determinism check needs at least two runs")
    outcomes = [make() for _ in range(runs)]
    _compare_all(outcomes, key, [f"run {k + 1}" for k in range(runs)])
    return outcomes


async def assert_same_runs_async(make: Callable[[], Awaitable[T]], *, runs: int = 2,
                                 key: Callable[[T], Any] | None = None) -> list[T]:
    """:func:`assert_same_runs` for a run that is a coroutine (awaited one after the other)."""
    if runs < 2:
        raise ValueError("a determinism check needs at least two runs")
    outcomes = [await make() for _ in range(runs)]
    _compare_all(outcomes, key, [f"run {k + 1}" for k in range(runs)])
    return outcomes


def assert_same_outcome(*makers: Callable[[], T], key: Callable[[T], Any] | None = None,
                        names: Sequence[str] | None = None) -> list[T]:
    """Run different routes to one result; each outcome must be identical to the first's.

    Args:
        makers: the routes, the reference first (serial before pool, Python engine or
            compiled engine, one speed-up before another).
        key: the part of each outcome that must be identical (default: all of it).
        names: a name per route for the failure message (default: ``route 1``, ...).

    Returns:
        The outcomes, in the order of ``makers``.
    """
    if len(makers) < 2:
        raise ValueError("comparing routes needs at least two")
    labels = list(names) if names is not None else [f"route {k + 1}" for k in range(len(makers))]
    if len(labels) != len(makers):
        raise ValueError("one name per route")
    outcomes = [m() for m in makers]
    _compare_all(outcomes, key, labels)
    return outcomes


@dataclass(frozen=True)
class SeededRuns(Generic[T]):
    """What :func:`check_seed_determinism` ran: the same-seed outcomes and the other seed's."""

    same: list[T]
    other: T | None


def check_seed_determinism(run: Callable[[int], T], seed: int, *, other_seed: int | None = None,
                           key: Callable[[T], Any] | None = None, runs: int = 2,
                           differ_key: Callable[[T], Any] | None = None,
                           not_even_close: bool = False) -> SeededRuns[T]:
    """``run(seed)`` ``runs`` times must be identical; ``run(other_seed)`` must differ.

    Args:
        run: one seeded run from scratch, returning its outcome.
        seed: the seed run several times.
        other_seed: a second seed whose run must differ (None: no such check).
        key: the part of the outcome that must be identical for one seed.
        runs: same-seed runs (at least 2).
        differ_key: the part that must differ for the other seed (default: ``key``).
        not_even_close: the other seed's ``differ_key`` must not even be allclose.

    Returns:
        The outcomes, for further checks.
    """
    same = assert_same_runs(lambda: run(seed), runs=runs, key=key)
    other = None
    if other_seed is not None:
        other = run(other_seed)
        assert_differ(same[0], other, key=differ_key or key, not_even_close=not_even_close,
                      what=f"seed {other_seed}'s run")
    return SeededRuns(same, other)


# ---------------------------------------------------------------------- outcomes


def fields(*names: str) -> Callable[[Any], dict[str, Any]]:
    """A key that keeps the named attributes of an outcome (``fields("x", "fun")(result)``)."""
    def project(obj: Any) -> dict[str, Any]:
        return {n: getattr(obj, n) for n in names}
    return project


def csv_rows(path: str | Path) -> list[dict[str, str]]:
    """A CSV file with a header as a list of row dicts (values as written, never parsed)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def file_bytes(directory: str | Path, pattern: str = "*", *, skip: Callable[[str], bool] | None = None,
               names: Iterable[str] | None = None) -> dict[str, bytes]:
    """The files of a run directory as ``{name: bytes}`` (compared exactly, by name).

    Args:
        directory: the directory.
        pattern: glob of the files to take.
        skip: names to leave out (e.g. files holding wall times).
        names: take exactly these names instead of globbing (a missing one raises).
    """
    d = Path(directory)
    if names is not None:
        return {n: (d / n).read_bytes() for n in sorted(names)}
    return {p.name: p.read_bytes() for p in sorted(d.glob(pattern))
            if p.is_file() and not (skip is not None and skip(p.name))}
