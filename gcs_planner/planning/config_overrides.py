"""Overrides of the planner's configuration: ``dotted.path=value`` pairs on a nested frozen dataclass (pure).

What ``--set KEY=VALUE`` means, for ``gcs-planner`` and the in-process tools alike. Overrides
are applied with ``dataclasses.replace``; a value string is converted to the type of the field
it replaces (int, float, bool, str, or a tuple of those, written ``1,2,3``). A key without dots
may name a field anywhere in the tree if exactly one field has that name (``max_evals=2000``,
``horizon_steps=8``). A key whose first part is a planner method (``cro.c1=0.3``,
``ga.pop_size=50``) applies only to that method's runs: the rest is looked up under the
config's ``optimizer`` field (the optimizer's own config), then anywhere in the tree; runs of
other methods ignore it. Unknown keys and unconvertible values raise ``ValueError`` naming the
key. :func:`parse_set_args` is the ``KEY=VALUE`` grammar.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

__all__ = ["Overrides", "apply_overrides", "parse_set_args"]

#: ``(key, value)`` pairs, applied in order (a later one wins).
Overrides = tuple[tuple[str, str], ...]


def parse_set_args(items: Sequence[str]) -> Overrides:
    """``["cro.c1=0.3", ...]`` -> ``(("cro.c1", "0.3"), ...)``: the ``--set KEY=VALUE`` grammar.

    Key and value are stripped; the value may contain ``=``.

    Raises:
        ValueError: an item without ``=`` or with an empty key.
    """
    out = []
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        out.append((key, value.strip()))
    return tuple(out)


def _convert(key: str, current: Any, value: Any) -> Any:
    """``value`` (a command-line string) as the type of the field's ``current`` value."""
    if not isinstance(value, str):
        return value
    if value.lower() in ("none", "null"):
        return None
    if isinstance(current, bool):
        low = value.lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"{key}: expected a boolean, got {value!r}")
    try:
        if isinstance(current, int):
            return int(value)
        if isinstance(current, float):
            return float(value)
        if isinstance(current, tuple):
            proto = current[0] if current else 0.0
            return tuple(_convert(key, proto, v) for v in value.split(",") if v.strip())
    except ValueError as exc:
        raise ValueError(f"{key}: cannot convert {value!r} to {type(current).__name__}") from exc
    if current is None:
        for cast in (int, float):
            try:
                return cast(value)
            except ValueError:
                pass
    return value


def _field_paths(cfg: Any, prefix: str = "") -> list[str]:
    """Every field's dotted path in a nested dataclass, parents before their fields."""
    paths = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        path = f"{prefix}{f.name}"
        paths.append(path)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            paths.extend(_field_paths(value, path + "."))
    return paths


def _replace_path(cfg: Any, parts: list[str], value: Any, key: str) -> Any:
    """``cfg`` with the field at ``parts`` set to ``value`` (converted); ValueError if unknown."""
    name = parts[0]
    if (not dataclasses.is_dataclass(cfg) or isinstance(cfg, type)
            or name not in {f.name for f in dataclasses.fields(cfg)}):
        raise ValueError(f"unknown config key {key!r}")
    current = getattr(cfg, name)
    if len(parts) == 1:
        new = _convert(key, current, value)
    else:
        new = _replace_path(current, parts[1:], value, key)
    return dataclasses.replace(cfg, **{name: new})


def _resolve_method_key(cfg: Any, key: str, method: str, methods: Sequence[str]) -> str | None:
    """Strip a method prefix: None if the key is for another method, else the dotted path."""
    head, _, rest = key.partition(".")
    if not rest or head not in methods:
        return key
    if head != method:
        return None
    paths = _field_paths(cfg)
    for cand in (f"optimizer.{rest}", rest):
        if cand in paths:
            return cand
    if "." not in rest:
        return rest  # resolved by unique field name below
    raise ValueError(f"unknown config key {key!r} for method {method!r}")


def apply_overrides(
    cfg: Any, overrides: Sequence[tuple[str, Any]], method: str = "",
    methods: Sequence[str] = ("cro", "ga", "pso", "cmaes", "lgvf", "random"),
) -> Any:
    """Apply dotted-path overrides to a nested frozen dataclass (returns a new one).

    Args:
        cfg: the planner's config (a nested frozen dataclass).
        overrides: ``(key, value)`` pairs, applied in order (a later one wins).
        method: the run's method: keys scoped to another method (``ga.pop_size``) are skipped.
        methods: the method names a key's first part may be.

    Raises:
        ValueError: an unknown or ambiguous key, or a value that does not convert.
    """
    for key0, value in overrides:
        key = _resolve_method_key(cfg, key0, method, methods)
        if key is None:
            continue
        path = key
        if "." not in key:
            matches = [p for p in _field_paths(cfg) if p.split(".")[-1] == key]
            if len(matches) != 1:
                raise ValueError(
                    f"config key {key!r} " + ("is unknown" if not matches else f"is ambiguous: {matches}")
                )
            path = matches[0]
        cfg = _replace_path(cfg, path.split("."), value, key0)
    return cfg
