"""Scenario files as TOML tables: reading the text, typed access to a table, writing it back.

The layer under :mod:`uavworld.map` (the map sections) and ``sim_vehicle.scenario`` (the
truth sections): where a scenario file comes from (a built-in name or a path), its TOML
parsed into tables, :class:`TableReader` for typed values whose errors name the file and the
key, and :func:`toml_text` to write tables back (tomli-w). The format itself is
``docs/scenario-format.md``.

Unknown keys are errors, not silently ignored: a reader asked to :meth:`TableReader.expect_keys`
(or a sub-table opened with ``keys=``) raises :class:`MapError` naming the file, the section,
the key and the nearest known one, so a typo such as ``fov_half_angle_dge`` beside the real
key does not leave the run on the default.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

__all__ = [
    "BUILTIN_SCENARIOS",
    "MapError",
    "TableReader",
    "parse_tables",
    "read_scenario_text",
    "toml_text",
]

#: Scenario files shipped with the package (``uavworld/scenarios/NAME.toml``).
BUILTIN_SCENARIOS = ("urban1", "urban2", "sparse", "dense", "downtown", "narrow", "windy", "evasive",
                     "downtown-pointable", "oldtown")


class MapError(ValueError):
    """A map (or scenario) file that cannot be used; the message names file, key and problem."""


def read_scenario_text(name_or_path: str | Path) -> tuple[str, str]:
    """Return (source label, TOML text) for a built-in name or a file path.

    The label is ``builtin:NAME`` for a built-in and the path as given otherwise; every
    error about the file starts with it.

    Raises:
        MapError: no such file, or it cannot be read as UTF-8 text.
    """
    text_name = str(name_or_path)
    if text_name in BUILTIN_SCENARIOS:
        res = resources.files("uavworld") / "scenarios" / f"{text_name}.toml"
        return f"builtin:{text_name}", res.read_text(encoding="utf-8")
    path = Path(name_or_path)
    if not path.exists():
        raise MapError(
            f"{path}: no such scenario file (built-ins are: {', '.join(BUILTIN_SCENARIOS)})"
        )
    try:
        return str(path), path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read scenario file: {exc}") from exc


def parse_tables(text: str, source: str) -> dict[str, Any]:
    """The TOML tables of a scenario file, or a :class:`MapError` naming ``source``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MapError(f"{source}: not valid TOML: {exc}") from exc


def _is_table(value: object) -> bool:
    """True for a TOML table or an array of tables (a section, at the top of a file)."""
    return isinstance(value, dict) or (
        isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value))


def _suggestion(key: str, known: Sequence[str], fmt: str, what: str) -> str:
    """``did you mean X?`` for the nearest known name, else the list of known names."""
    near = difflib.get_close_matches(key, list(known), n=1)
    if near:
        return f"did you mean {fmt.format(near[0])}?"
    return f"known {what}: {', '.join(fmt.format(k) for k in known)}"


class TableReader:
    """Typed access to one TOML table with errors that name file and key.

    Args:
        source: the file's label (:func:`read_scenario_text`), the start of every message.
        table: the parsed table.
        prefix: dotted path of the table's keys in messages (``"sensor."``; ``""`` at the top).
        label: how messages name the table as a section (``"[sensor]"``,
            ``"[[buildings]] #3"``; ``""`` at the top).
    """

    def __init__(self, source: str, table: dict[str, Any], prefix: str, label: str = "") -> None:
        self.source = source
        self.table = table
        self.prefix = prefix
        self.label = label

    def _key(self, key: str) -> str:
        return f"{self.prefix}{key}" if self.prefix else key

    def fail(self, key: str, what: str) -> MapError:
        """The :class:`MapError` for ``key`` of this table: ``SOURCE: key 'PATH': WHAT``."""
        return MapError(f"{self.source}: key '{self._key(key)}': {what}")

    def expect_keys(self, keys: Sequence[str], sections: Sequence[str] = ()) -> TableReader:
        """Check that the table holds only ``keys`` (values) and ``sections`` (tables); returns self.

        Raises:
            MapError: naming the first unknown key or section and the nearest known one, e.g.
                ``my_city.toml: unknown key [sensor] fov_half_angle_dge (did you mean
                fov_half_angle_deg?)`` or ``my_city.toml: unknown section [sensr] (did you
                mean [sensor]?)``.
        """
        for key, value in self.table.items():
            if key in keys or key in sections:
                continue
            if sections and _is_table(value):
                fmt = "[[{}]]" if isinstance(value, list) else "[{}]"
                hint = _suggestion(key, sections, fmt, "sections")
                raise MapError(f"{self.source}: unknown section {fmt.format(key)} ({hint})")
            where = f"{self.label} " if self.label else ""
            hint = _suggestion(key, keys, "{}", "keys")
            raise MapError(f"{self.source}: unknown key {where}{key} ({hint})")
        return self

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        strict_min: bool = False,
    ) -> float:
        """The finite number at ``key`` as a float (``default`` when absent; None: required).

        Args:
            key: the key in this table.
            default: value when the key is absent; None makes the key required.
            minimum: lower bound (inclusive, or exclusive with ``strict_min``).
            maximum: upper bound (inclusive).
            strict_min: the value must be greater than ``minimum``.

        Raises:
            MapError: missing, not a number (booleans are not), not finite or out of bounds.
        """
        if key not in self.table:
            if default is None:
                raise self.fail(key, "missing (required)")
            return float(default)
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(key, f"must be finite, got {value}")
        if minimum is not None:
            if strict_min and value <= minimum:
                raise self.fail(key, f"must be > {minimum:g}, got {value:g}")
            if not strict_min and value < minimum:
                raise self.fail(key, f"must be >= {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self.fail(key, f"must be <= {maximum:g}, got {value:g}")
        return value

    def optional_number(self, key: str) -> float | None:
        """The number at ``key`` (as :meth:`number`), None when the key is absent."""
        if key not in self.table:
            return None
        return self.number(key)

    def integer(self, key: str, default: int) -> int:
        """The integer at ``key`` (``default`` when absent).

        Raises:
            MapError: the value is not an integer (booleans and floats are not).
        """
        if key not in self.table:
            return default
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"expected an integer, got {value!r}")
        return value

    def choice(self, key: str, default: str, choices: Sequence[str]) -> str:
        """The string at ``key``, one of ``choices`` (``default`` when absent).

        Raises:
            MapError: not a string, or not one of ``choices`` (the message lists them).
        """
        if key not in self.table:
            return default
        value = self.table[key]
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, got {type(value).__name__} {value!r}")
        if value not in choices:
            listed = ", ".join(f'"{c}"' for c in choices)
            raise self.fail(key, f"must be one of {listed}, got {value!r}")
        return value

    def sub(self, key: str, *, required: bool = False, keys: Sequence[str] | None = None) -> TableReader:
        """The reader of sub-table ``key`` (an empty one when absent and not ``required``).

        Args:
            key: the sub-table's key (a section name at the top of the file).
            required: a missing sub-table is an error.
            keys: when given, the keys the sub-table may hold (:meth:`expect_keys`).

        Raises:
            MapError: missing though required, not a table, or an unknown key in it.
        """
        if key not in self.table:
            if required:
                raise self.fail(key, "missing table (required)")
            return TableReader(self.source, {}, self._key(key) + ".", f"[{self._key(key)}]")
        value = self.table[key]
        if not isinstance(value, dict):
            raise self.fail(key, f"expected a table, got {type(value).__name__}")
        reader = TableReader(self.source, value, self._key(key) + ".", f"[{self._key(key)}]")
        return reader if keys is None else reader.expect_keys(keys)

    def array_of_tables(self, key: str, *, keys: Sequence[str] | None = None) -> list[TableReader]:
        """Readers of the tables of array ``key`` (``[[key]]``; none when absent).

        Args:
            key: the array's key.
            keys: when given, the keys each table may hold (:meth:`expect_keys`).

        Raises:
            MapError: not an array of tables, or an unknown key in one of them.
        """
        value = self.table.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(key, "expected an array of tables ([[...]])")
        readers = [TableReader(self.source, v, f"{self._key(key)}[{i}].", f"[[{self._key(key)}]] #{i + 1}")
                   for i, v in enumerate(value)]
        if keys is not None:
            for r in readers:
                r.expect_keys(keys)
        return readers


def toml_text(tables: Mapping[str, Any], arrays: Mapping[str, Sequence[Mapping[str, Any]]]) -> str:
    """TOML text of ``tables`` (top-level values first, then one section per table) and ``arrays``.

    tomli-w writes every value and table. Each array of tables follows as ``[[name]]`` blocks,
    one per table, written table by table because tomli-w would write a short array of
    tables as one inline array above the first section header, which is valid TOML but not
    the documented layout of a scenario file. Sections are separated by one blank line.

    Args:
        tables: top-level keys and sections, in file order (None values are not allowed).
        arrays: array name (a bare key) -> its tables, written after ``tables``.
    """
    parts = [tomli_w.dumps(tables)] if tables else []
    for name, rows in arrays.items():
        parts += [f"[[{name}]]\n" + tomli_w.dumps(row) for row in rows]
    return "\n".join(parts)
