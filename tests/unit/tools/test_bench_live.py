"""tools.bench_live: the per-decision breakdown read from a ground-station summary."""

from __future__ import annotations

import numpy as np

from tools.bench.live import VARIANTS, decision_times, main


def test_decision_times_split_loop_worker_and_hop():
    summary = {"extra": {"decision_wall_log": [
        {"t_s": 0.0, "solve_ms": 500.0, "solve_inner_ms": 480.0},  # warm-up, not counted
        {"t_s": 1.0, "solve_ms": 15.0, "solve_inner_ms": 12.0},
        {"t_s": 2.0, "solve_ms": 25.0, "solve_inner_ms": 10.0},
    ]}}
    t = decision_times(summary, warmup=1)
    np.testing.assert_allclose(t["loop"], [15.0, 25.0])
    np.testing.assert_allclose(t["worker"], [12.0, 10.0])
    np.testing.assert_allclose(t["hop"], [3.0, 15.0])
    assert decision_times({}, warmup=0)["loop"].size == 0


def test_unknown_variant_is_refused(capsys):
    assert main(["--variants", "process,gpu"]) == 2
    assert "unknown variant" in capsys.readouterr().err
    assert set(VARIANTS) == {"process", "process-no-rerun", "thread"}
