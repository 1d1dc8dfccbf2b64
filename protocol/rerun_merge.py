"""One Rerun recording per run, saved in parts: where each process saves its part, and the merge.

Both processes of a run log into ONE Rerun recording: the same application id
(:data:`protocol.rerun_sinks.APP_ID`) and the same recording id (made once by whoever launches
the run, :func:`protocol.rerun_sinks.new_recording_id`, and passed to both). A live viewer
merges the two streams by itself. For a single ``.rrd`` file each process saves its own part
(``save=``:func:`part_path`) and the launcher merges the parts at the end with
:func:`merge_recordings`, which runs the ``rerun rrd optimize`` command of the bundled CLI
(merge and compact). That choice (rather than a recorder process ``rerun --save`` that both
connect to) is deliberate:

- a part saved by a process that was killed still merges (its rows were flushed; only
  the footer is missing), whereas a ``rerun --port P --save f.rrd`` recorder never writes
  the footer, neither on SIGTERM nor on SIGINT, so its file must be post-processed anyway
  and a recorder crash loses both sides (``docs/results/design-notes.md``);
- no extra process, port or display is needed, and each process keeps whatever live
  sinks it was given.

This module is I/O glue (files, a subprocess); nothing in the pure core uses it.
"""

from __future__ import annotations

import logging
import os
import subprocess
from collections.abc import Sequence
from pathlib import Path

from protocol.rerun_sinks import rerun_cli_binary

__all__ = ["merge_recordings", "part_path"]

log = logging.getLogger(__name__)


def part_path(out: str | Path, app: str) -> Path:
    """Where process ``app`` saves its part of the recording ``out`` (``run.rrd`` -> ``run.sim.rrd``)."""
    p = Path(out)
    return p.with_name(f"{p.stem}.{app}{p.suffix or '.rrd'}")


def merge_recordings(
    parts: Sequence[str | Path], out: str | Path, *, remove_parts: bool = False, timeout_s: float = 120.0
) -> Path:
    """Merge the ``.rrd`` parts of one run into a single recording file ``out``.

    Runs ``rerun rrd optimize PART... -o OUT`` (rerun 0.41) with the bundled binary: it merges
    the parts and compacts their chunks (a live recording logs many small chunks, which the
    viewer reports as "may be unoptimized"; figures in ``docs/results/design-notes.md``).
    Parts that do not exist (a process that never logged) are skipped with a warning;
    parts without a footer (a killed process) merge fine. The result has a footer, so
    ``rerun.chunk.RrdReader(out).store()`` works on it. The CLI's one-time analytics
    notice goes to its stderr, which is captured and logged at debug level
    (``rerun analytics disable`` turns analytics off for good).

    Args:
        parts: the part files (e.g. :func:`part_path` of ``out`` for "planner" and "sim").
        out: the merged file to write (replaced if it exists; may be one of ``parts``).
        remove_parts: delete the parts after a successful merge.
        timeout_s: give up after this long.

    Returns:
        ``out`` as a Path.

    Raises:
        FileNotFoundError: no part exists, or the rerun CLI is missing.
        RuntimeError: the CLI failed (its message is included).
    """
    out_p = Path(out)
    existing = [Path(p) for p in parts if Path(p).is_file()]
    for p in parts:
        if not Path(p).is_file():
            log.warning("rerun merge: part %s does not exist, skipped", p)
    if not existing:
        raise FileNotFoundError(f"rerun merge: none of the parts exist: {[str(p) for p in parts]}")
    out_p.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_p.with_name(out_p.name + ".merging")
    cmd = [str(rerun_cli_binary()), "rrd", "optimize", *map(str, existing), "-o", str(tmp)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired as exc:
        tmp.unlink(missing_ok=True)
        raise RuntimeError(f"rerun rrd optimize timed out after {timeout_s} s") from exc
    log.debug("rerun rrd optimize stderr: %s", proc.stderr)
    if proc.returncode != 0 or not tmp.is_file():
        tmp.unlink(missing_ok=True)
        tail = "\n".join(proc.stderr.strip().splitlines()[-5:])
        raise RuntimeError(f"rerun rrd optimize failed (exit {proc.returncode}): {tail}")
    os.replace(tmp, out_p)
    if remove_parts:
        for p in existing:
            if p.resolve() != out_p.resolve():
                p.unlink(missing_ok=True)
    log.info("rerun: merged %d part(s) into %s", len(existing), out_p)
    return out_p
