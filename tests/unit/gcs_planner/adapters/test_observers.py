"""The ground station's observer fan-out: every observer is told, a failing one never stops the rest."""

from __future__ import annotations

import logging

import numpy as np

from gcs_planner.adapters.observers import Observer, ObserverBase, Observers
from gcs_planner.contract import TargetFix
from gcs_planner.summary import LinkEvent


class _Recorder(ObserverBase):
    def __init__(self, fail: bool = False) -> None:
        self.fail = fail
        self.seen: list[str] = []

    def on_fix(self, fix: TargetFix) -> None:
        self.seen.append(f"fix {fix.sysid}")
        if self.fail:
            raise RuntimeError("broker gone")

    def on_event(self, ev: LinkEvent) -> None:
        self.seen.append(ev.kind)
        if self.fail:
            raise RuntimeError("viewer gone")

    def close(self) -> None:
        self.seen.append("closed")
        if self.fail:
            raise OSError("disk full")


def test_a_failing_observer_is_logged_and_the_others_still_hear_everything(caplog):
    bad, good = _Recorder(fail=True), _Recorder()
    obs = Observers([bad, good])
    assert all(isinstance(o, Observer) for o in obs)
    with caplog.at_level(logging.ERROR, logger="gcs_planner.adapters.observers"):
        obs.fix(TargetFix(2, 1.0, np.zeros(2), None, 5.0))
        obs.event(LinkEvent("lost", 3, 4.0, 1.0))
        obs.close()
    assert bad.seen == good.seen == ["fix 2", "lost", "closed"]
    assert [r.getMessage() for r in caplog.records] == ["_Recorder.on_fix failed", "_Recorder.on_event failed",
                                                        "_Recorder.close failed"]
