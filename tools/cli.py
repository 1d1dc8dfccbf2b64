"""Plain text for command-line help from reStructuredText docstrings (pure)."""

from __future__ import annotations

import re

__all__ = ["plain", "summary_line"]

_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")


def plain(text: str) -> str:
    """``x`` -> x, :func:`a.b` -> a.b, *x* -> x: what a terminal should show."""
    text = _ROLE.sub(r"\1", text)
    text = text.replace("``", "")
    return re.sub(r"(?<![\w*])\*([^*\s][^*]*)\*(?![\w*])", r"\1", text)


def summary_line(doc: str | None) -> str:
    """The first line of a module docstring, as plain text."""
    return plain((doc or "").strip().splitlines()[0]) if doc and doc.strip() else ""
