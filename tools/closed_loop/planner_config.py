"""Planner configuration overrides from the command line (``--set cro.c1=0.3``, ``--max-evals``).

The ``KEY=VALUE`` grammar is :func:`tools.cli.parse_set_args`; this module says what a key means.

The planner factory's module may expose ``default_config(method, city_map)`` returning a
(nested) frozen dataclass. Overrides are ``dotted.path=value`` pairs applied with
``dataclasses.replace``; a value string is converted to the type of the field it replaces
(int, float, bool, str, or a tuple of those, written ``1,2,3``). A key without dots may name
a field anywhere in the tree if exactly one field has that name (``max_evals=2000``).
A key whose first part is a planner method (``cro.c1=0.3``, ``ga.pop_size=50``) applies only to
that method's runs: the rest is looked up under the config's ``optimizer`` field (the
optimizer's own config), then anywhere in the tree; runs of other methods ignore it.
Unknown keys and unconvertible values raise ``ValueError`` naming the key.

With no overrides and the wall-clock guard kept, the factory receives ``config=None`` (its own
defaults).
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Sequence
from typing import Any

from uavworld.map import CityMap

__all__ = ["apply_overrides", "build_config"]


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
    if not dataclasses.is_dataclass(cfg) or name not in {f.name for f in dataclasses.fields(cfg)}:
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


def build_config(
    factory_ref: str, method: str, city_map: CityMap, overrides: Sequence[tuple[str, Any]],
    *, time_guard: bool = True,
) -> Any:
    """The ``config`` argument for the planner factory: ``None`` or the overridden default.

    Args:
        factory_ref: ``module:function`` of the factory; its module's ``default_config`` is used.
        method: the run's method (method-scoped keys for other methods are skipped).
        city_map: the map the planner is given (``Scenario.map``; never the scenario's truth).
        overrides: ``(key, value)`` pairs.
        time_guard: keep the planner's wall-clock guard per solve. When False and the config
            has a ``max_time_s`` field, it is set to None *before* the overrides (so
            ``--set max_time_s=...`` still wins): solves then stop on evaluations only, and a
            run is the same on any machine, under any load and with any worker count.
    """
    module = importlib.import_module(factory_ref.partition(":")[0])
    default = getattr(module, "default_config", None)
    if default is None:
        if overrides:
            raise ValueError(f"{factory_ref}: module has no default_config(method, scenario); cannot apply --set")
        return None
    cfg = default(method, city_map)
    if not time_guard and dataclasses.is_dataclass(cfg) and "max_time_s" in {f.name for f in dataclasses.fields(cfg)}:
        cfg = dataclasses.replace(cfg, max_time_s=None)
    elif not overrides:
        return None
    return apply_overrides(cfg, overrides, method)
