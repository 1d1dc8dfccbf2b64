"""Telemetry log writer (``--tlog PATH``): the format pymavlink's tools and MAVExplorer read.

Each frame is stored as an 8-byte big-endian unsigned timestamp (microseconds since the
Unix epoch, wall clock) followed by the raw MAVLink frame exactly as it was on the wire
(signature included). This is what MAVProxy writes and what
``pymavlink.mavutil.mavlink_connection("x.tlog")`` reads back.
"""

from __future__ import annotations

import logging
import struct
import time
from pathlib import Path
from typing import BinaryIO

__all__ = ["TlogWriter"]

log = logging.getLogger(__name__)
_TS = struct.Struct(">Q")


class TlogWriter:
    """Append frames to a .tlog file (buffered; flushed at most every ``flush_s`` seconds)."""

    def __init__(self, path: str | Path, flush_s: float = 1.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self.frames = 0
        self._flush_s = flush_s
        self._last_flush = time.monotonic()

    def write(self, raw: bytes, unix_s: float | None = None) -> None:
        """Store one raw frame stamped with ``unix_s`` (default: now)."""
        if self._fh.closed:
            return
        ts = time.time() if unix_s is None else unix_s
        self._fh.write(_TS.pack(int(ts * 1e6)) + raw)
        self.frames += 1
        now = time.monotonic()
        if now - self._last_flush > self._flush_s:
            self._fh.flush()
            self._last_flush = now

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if not self._fh.closed:
            self._fh.close()
            log.info("tlog: %d frames written to %s", self.frames, self.path)
