"""Loss estimate from MAVLink sequence numbers: gaps, wrap-around, duplicates, late frames, restarts."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.link.quality import MAX_GAP, SeqTracker


def test_clean_stream_with_wraparound_has_no_loss():
    t = SeqTracker()
    for k in range(1000):
        assert t.observe(1, 1, k % 256)
    q = t.quality()
    assert q.received == 1000 and q.lost == 0 and q.loss == 0.0 and q.resets == 0


def test_gaps_count_as_losses_across_the_wrap():
    t = SeqTracker()
    for s in (250, 251, 253, 254, 2, 3):  # lost 252, 255, 0, 1
        t.observe(1, 1, s)
    q = t.quality()
    assert q.lost == 4 and q.received == 6
    assert q.loss == pytest.approx(4 / 10)


def test_duplicates_are_refused_and_counted():
    t = SeqTracker()
    assert t.observe(1, 1, 10)
    assert t.observe(1, 1, 11)
    assert not t.observe(1, 1, 11)
    assert not t.observe(1, 1, 10)
    q = t.quality()
    assert q.duplicates == 2 and q.received == 2 and q.lost == 0


def test_a_late_frame_takes_its_loss_back():
    t = SeqTracker()
    for s in (1, 2, 4, 5):
        t.observe(1, 1, s)
    assert t.quality().lost == 1
    assert t.observe(1, 1, 3)  # reordered, not lost
    q = t.quality()
    assert q.lost == 0 and q.late == 1 and q.received == 5


def test_sources_are_independent_and_restart_is_not_loss():
    t = SeqTracker()
    for k in range(5):
        t.observe(1, 1, k)
        t.observe(1, 191, 100 + k)
    assert t.quality().lost == 0
    t.observe(1, 1, 4 + MAX_GAP + 10)  # a restart of the sender
    q = t.quality()
    assert q.resets == 1 and q.lost == 0


@pytest.mark.parametrize("p", [0.1, 0.3, 0.5])
def test_random_loss_is_estimated(p):
    rng = np.random.default_rng(5)
    t = SeqTracker()
    n = 20000
    for k in range(n):
        if rng.random() >= p or k == 0:
            t.observe(2, 1, k % 256)
    q = t.quality()
    assert q.loss == pytest.approx(p, abs=0.02)
    assert q.loss_recent == pytest.approx(p, abs=0.08)


def test_a_late_frame_is_taken_back_from_the_recent_loss_too():
    t = SeqTracker()
    for seq in (0, 1, 3, 4, 2):  # 2 overtaken (e.g. by a frame that bypassed a delay)
        assert t.observe(1, 1, seq)
    q = t.quality()
    assert q.lost == 0 and q.late == 1 and q.loss == 0.0 and q.loss_recent == 0.0
