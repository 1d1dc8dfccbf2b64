"""Where things are: the repository's root, for tests that start processes or read its files."""

from __future__ import annotations

from pathlib import Path

#: The repository's root (the directory holding ``pyproject.toml``).
REPO = Path(__file__).resolve().parents[2]
