"""What every command's command line shares (pure): plain help text, seed and time lists.

- :func:`plain` / :func:`summary_line`: reStructuredText docstrings as terminal text;
- :func:`parse_seeds`: the one seed-list grammar (``0-9``, ``0,3,5``, ``0-2,7``);
- :func:`parse_times`: a comma list of times.
"""

from __future__ import annotations

import re

__all__ = ["parse_seeds", "parse_times", "plain", "summary_line"]

_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")


def plain(text: str) -> str:
    """``x`` -> x, :func:`a.b` -> a.b, *x* -> x: what a terminal should show."""
    text = _ROLE.sub(r"\1", text)
    text = text.replace("``", "")
    return re.sub(r"(?<![\w*])\*([^*\s][^*]*)\*(?![\w*])", r"\1", text)


def summary_line(doc: str | None) -> str:
    """The first line of a module docstring, as plain text."""
    return plain((doc or "").strip().splitlines()[0]) if doc and doc.strip() else ""


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"0,3,5"``, ``"0-2,7"`` -> sorted unique ints."""
    seeds: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        a, sep, b = part.partition("-")
        try:
            if sep:
                lo, hi = int(a), int(b)
                if hi < lo:
                    raise ValueError
                seeds.update(range(lo, hi + 1))
            else:
                seeds.add(int(part))
        except ValueError:
            raise ValueError(f"bad seed list {text!r}: use e.g. 0-9 or 0,3,5") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"bad seed list {text!r}: need non-negative seeds")
    return sorted(seeds)


def parse_times(text: str) -> tuple[float, ...]:
    """``"10,20.5"`` -> (10.0, 20.5); raises ValueError on a bad number."""
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"bad time list {text!r}: use e.g. 10,20,30") from None
