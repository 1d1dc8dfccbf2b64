"""Seeded link impairments: rates, bursts, delays, duplicates, reordering, and the --link parser."""

from __future__ import annotations

import numpy as np
import pytest

from sim_vehicle.impairments import (
    DUPLICATE_GAP_S,
    REORDER_HOLD_S,
    ImpairedChannel,
    LinkImpairment,
    LinkSpecError,
    parse_link_spec,
)
from tests.helpers.determinism import check_seed_determinism


def _run(imp: LinkImpairment, n: int = 20000, seed: int = 1, dt: float = 0.02):
    ch = ImpairedChannel(imp, np.random.default_rng(seed))
    kept: list[tuple[float, int]] = []
    for k in range(n):
        t = k * dt
        ch.submit(t, k.to_bytes(4, "little"))
        for f in ch.due(t):
            kept.append((t, int.from_bytes(f, "little")))
    for f in ch.due(1e9):
        kept.append((1e9, int.from_bytes(f, "little")))
    return ch, kept


def test_clean_link_delivers_everything_at_once_in_order():
    ch, kept = _run(LinkImpairment(), n=500)
    assert [k for _, k in kept] == list(range(500))
    assert all(t == pytest.approx(k * 0.02) for t, k in kept)
    assert ch.dropped == ch.duplicated == ch.delayed == 0


@pytest.mark.parametrize("loss", [0.1, 0.3, 0.5])
def test_independent_loss_rate(loss):
    ch, kept = _run(LinkImpairment(loss=loss))
    rate = ch.dropped / ch.submitted
    assert rate == pytest.approx(loss, abs=0.015)
    assert len(kept) == ch.submitted - ch.dropped


def _loss_runs(imp: LinkImpairment, n: int = 40000, seed: int = 3) -> tuple[np.ndarray, list[int]]:
    """Which of ``n`` frames were lost, and the lengths of the runs of consecutive losses."""
    ch = ImpairedChannel(imp, np.random.default_rng(seed))
    lost = []
    for k in range(n):
        before = ch.dropped
        ch.submit(k * 0.02, b"x")
        lost.append(ch.dropped > before)
    runs, cur = [], 0
    for x in lost:
        if x:
            cur += 1
        elif cur:
            runs.append(cur)
            cur = 0
    return np.array(lost), runs


def test_gilbert_elliott_bursts_have_the_asked_rate_and_length():
    lost, runs = _loss_runs(LinkImpairment(loss=0.3, burst=4.0))
    assert lost.mean() == pytest.approx(0.3, abs=0.02)
    assert np.mean(runs) == pytest.approx(4.0, rel=0.1)
    # independent losses of the same rate have much shorter runs (~1/(1-0.3) = 1.43)
    _, runs2 = _loss_runs(LinkImpairment(loss=0.3))
    assert np.mean(runs2) < 1.7


def test_delay_and_jitter_hold_frames_in_sim_time():
    ch = ImpairedChannel(LinkImpairment(delay_s=0.3, jitter_s=0.1), np.random.default_rng(0))
    ch.submit(1.0, b"a")
    assert ch.due(1.29) == []
    assert ch.next_due_s() is not None and 1.3 <= ch.next_due_s() <= 1.4
    assert ch.due(1.4) == [b"a"]
    assert ch.delayed == 1 and ch.pending == 0


def test_duplicates_and_reorders_are_counted_and_real():
    ch, kept = _run(LinkImpairment(dup=0.2, reorder=0.2), n=5000)
    ids = [k for _, k in kept]
    assert len(ids) == 5000 + ch.duplicated
    assert ch.duplicated / 5000 == pytest.approx(0.2, abs=0.02)
    assert set(ids) == set(range(5000))
    inversions = sum(1 for a, b in zip(ids, ids[1:]) if b < a)
    assert inversions > 0.1 * 5000  # reordered frames arrive after later ones
    assert REORDER_HOLD_S > DUPLICATE_GAP_S > 0


def test_same_seed_same_fate_and_other_seed_differs():
    imp = LinkImpairment(loss=0.3, jitter_s=0.05, dup=0.1, reorder=0.1, burst=2.0)
    check_seed_determinism(lambda seed: _run(imp, n=3000, seed=seed)[1], 7, other_seed=8)


def test_parse_link_spec():
    s = parse_link_spec("all:loss=0.1,delay=0.1")
    assert s.sysids is None and s.impairment.loss == 0.1 and s.impairment.delay_s == 0.1
    assert s.applies_to(7)
    s = parse_link_spec("1,3:loss=0.3,burst=3,jitter=0.05,dup=0.01,reorder=0.02")
    assert s.sysids == frozenset({1, 3}) and not s.applies_to(2)
    assert s.impairment.burst == 3.0 and s.impairment.jitter_s == 0.05


@pytest.mark.parametrize("bad, what", [
    ("loss=0.1", "expected SYSIDS"),
    ("all:", "expected SYSIDS"),
    ("x:loss=0.1", "comma list of integers"),
    ("0:loss=0.1", "1..255"),
    ("all:los=0.1", "unknown setting"),
    ("all:loss=abc", "needs a number"),
    ("all:loss=0.1,loss=0.2", "given twice"),
    ("all:loss=1.5", "probability"),
    ("all:loss=1", "must be < 1"),
    ("all:delay=-1", "delay must be in"),
    ("all:burst=0.5", "burst"),
    ("all:loss=0.9,burst=2", "impossible"),
    ("all:loss=nan", "probability"),
])
def test_parse_link_spec_rejects_bad_values_clearly(bad, what):
    with pytest.raises(LinkSpecError, match=what):
        parse_link_spec(bad)


def test_link_outage_parser_and_the_silent_window() -> None:
    from sim_vehicle.impairments import FleetLinks, LinkOutage, parse_link_outage

    assert parse_link_outage("2:10:20") == LinkOutage(2, 10.0, 20.0)
    for bad in ("1:5", "1:5:5", "0:1:2", "x:1:2", "1:2:3:4"):
        with pytest.raises(LinkSpecError, match="SYSID:T_START:T_END"):
            parse_link_outage(bad)
    links = FleetLinks((), (LinkOutage(2, 10.0, 20.0),), 2, np.random.default_rng(0))
    assert not links.any
    assert [links.silent(1, t) for t in (9.99, 10.0, 19.99, 20.0)] == [False, True, True, False]
    assert not any(links.silent(0, t) for t in (9.99, 10.0, 15.0, 20.0))  # sysid 1 is not named
    assert not FleetLinks((), (), 2, np.random.default_rng(0)).silent(1, 15.0)
