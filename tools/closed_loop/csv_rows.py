"""CSV text of result rows, with the one number format every campaign output uses.

Floats are written as ``repr(round(v, 6))``: six decimals at most, and the shortest text that
reads back as that rounded value, so a file is the same on every machine and a re-run can be
compared with ``diff``. The summary, the decision logs, the convergence rows and the
leaderboard all go through :func:`format_cell`.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["format_cell", "rows_to_csv"]


def format_cell(value: Any) -> Any:
    """A float as ``repr(round(value, 6))`` (``nan``, ``inf`` as such); anything else unchanged."""
    if isinstance(value, float):
        return repr(round(value, 6))
    return value


def rows_to_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """CSV text of dict rows; columns = union of keys in first-seen order, blanks where absent."""
    cols = list(dict.fromkeys(key for r in rows for key in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, restval="", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: format_cell(v) for k, v in r.items()})
    return buf.getvalue()
