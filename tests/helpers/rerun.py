"""Read .rrd recordings back in tests (rerun-sdk 0.41: rerun.chunk.RrdReader + pyarrow)."""

from __future__ import annotations

import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class EntityRows:
    """All rows logged to one entity: its columns as Python lists, concatenated over chunks."""

    static: bool = False
    rows: int = 0  # temporal rows
    static_rows: int = 0
    columns: dict[str, list[Any]] = field(default_factory=lambda: defaultdict(list))


def read_rrd(path: str | Path) -> dict[str, EntityRows]:
    """Every entity of the (single) recording in ``path`` with its rows, by entity path.

    Time columns (timelines) come back as int64 nanoseconds; row-id columns are dropped.
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # parts without footer warn; we read eagerly anyway
        reader = RrdReader(str(path))
        out: dict[str, EntityRows] = {}
        for ch in reader.stream():
            rb = ch.to_record_batch()
            ent = out.setdefault(ch.entity_path, EntityRows())
            ent.static = ent.static or ch.is_static
            if ch.is_static:
                ent.static_rows += ch.num_rows
            else:
                ent.rows += ch.num_rows
            for name in rb.schema.names:
                col = rb.column(name)
                if pa.types.is_timestamp(col.type) or pa.types.is_duration(col.type):
                    col = col.cast(pa.int64())  # nanoseconds
                elif name.startswith("rerun.controls."):
                    continue
                ent.columns[name].extend(col.to_pylist())
    return out


def seconds(values: list[Any]) -> list[float]:
    """A duration timeline column (nanoseconds) as float seconds."""
    return [v * 1e-9 for v in values]
