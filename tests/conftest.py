"""Shared pytest configuration. Area-specific fixtures live in tests/helpers/*.py."""

import os

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
