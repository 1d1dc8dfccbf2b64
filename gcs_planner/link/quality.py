"""Per-link loss estimate from MAVLink sequence numbers (pure).

Every MAVLink frame carries an 8-bit sequence number that its sender increments per frame
(per system and component). A gap in the numbers received from one source means frames were
lost on the way; a number seen again within the recent window is a duplicate (or a late,
reordered frame). :class:`SeqTracker` turns that into the counts and the loss fraction the
ground station reports in its summary, MQTT state and Rerun (``/metrics/link/<sysid>/loss``).

Rules, per source (sysid, compid):

- the first frame only sets the reference;
- a forward step ``d = (seq - last) mod 256`` with ``1 <= d <= MAX_GAP`` counts ``d - 1`` lost
  frames and moves the reference;
- ``seq`` equal to one of the last :data:`HISTORY` numbers accepted is a duplicate or a late
  frame: it is counted (``duplicates``), and if it had been counted lost it is taken back from
  the losses (``late``);
- any other jump (``d > MAX_GAP``, e.g. the sender restarted) resets the reference without
  counting losses (``resets``).

The loss fraction is ``lost / (received_unique + lost)`` over the whole run and over a sliding
window of the last :data:`WINDOW` expected frames (a late frame is taken back from both).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

__all__ = ["HISTORY", "MAX_GAP", "WINDOW", "LinkQuality", "SeqTracker"]

#: Largest forward step read as losses (larger jumps are a restart of the sender).
MAX_GAP = 128
#: Recently accepted sequence numbers remembered to spot duplicates and late frames.
HISTORY = 64
#: Expected frames in the sliding loss window.
WINDOW = 500


@dataclass
class _Source:
    last: int
    recent: deque[int] = field(default_factory=lambda: deque(maxlen=HISTORY))
    #: sequence numbers counted lost -> their entry in the loss window (flipped if they come late)
    missing: dict[int, list[int]] = field(default_factory=dict)


@dataclass(frozen=True)
class LinkQuality:
    """Counts of one link (all sources of one vehicle together)."""

    received: int
    lost: int
    duplicates: int
    late: int
    resets: int
    loss: float
    loss_recent: float

    def as_dict(self) -> dict[str, float | int]:
        """The counts and loss fractions as a plain dict (summary, MQTT)."""
        return {"received": self.received, "lost": self.lost, "duplicates": self.duplicates,
                "late": self.late, "resets": self.resets, "loss": round(self.loss, 4),
                "loss_recent": round(self.loss_recent, 4)}


class SeqTracker:
    """Loss, duplicate and reorder counts of the frames one vehicle sends."""

    def __init__(self) -> None:
        self._sources: dict[tuple[int, int], _Source] = {}
        self.received = 0  # unique frames
        self.lost = 0
        self.duplicates = 0
        self.late = 0
        self.resets = 0
        self._window: deque[list[int]] = deque(maxlen=WINDOW)  # [1] = lost, [0] = received

    def observe(self, sysid: int, compid: int, seq: int) -> bool:
        """Account one received frame; False when it is a duplicate (drop it, do not act twice)."""
        seq &= 0xFF
        key = (sysid, compid)
        src = self._sources.get(key)
        if src is None:
            src = self._sources[key] = _Source(last=seq)
            src.recent.append(seq)
            self._accept()
            return True
        if seq in src.recent:
            self.duplicates += 1
            return False
        d = (seq - src.last) & 0xFF
        behind = (src.last - seq) & 0xFF
        if seq in src.missing and behind <= HISTORY:  # counted lost, arrived late: only reordered
            src.missing.pop(seq)[0] = 0  # not lost in the window either
            self.lost -= 1
            self.late += 1
            src.recent.append(seq)
            self.received += 1
            return True
        if 1 <= d <= MAX_GAP:
            for k in range(1, d):
                gap_seq = (src.last + k) & 0xFF
                entry = [1]
                src.missing[gap_seq] = entry
                self.lost += 1
                self._window.append(entry)
            src.last = seq
        else:
            self.resets += 1
            src.missing.clear()
            src.last = seq
        # forget losses too old to be late any more (their numbers come round again)
        src.missing = {s: e for s, e in src.missing.items() if ((src.last - s) & 0xFF) <= HISTORY}
        src.recent.append(seq)
        self._accept()
        return True

    def _accept(self) -> None:
        self.received += 1
        self._window.append([0])

    def quality(self) -> LinkQuality:
        """The counts so far, and the loss fractions overall and over the recent window."""
        total = self.received + self.lost
        win = len(self._window)
        return LinkQuality(
            received=self.received, lost=self.lost, duplicates=self.duplicates, late=self.late,
            resets=self.resets, loss=(self.lost / total) if total else 0.0,
            loss_recent=(sum(e[0] for e in self._window) / win) if win else 0.0)
