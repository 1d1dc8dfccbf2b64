"""The plan follower (the roll streamed between decisions) and the link's pieces."""

from __future__ import annotations

import pytest

from gcs_planner.link.plan_follower import PlanFollower


def test_follower_walks_the_plan_keeps_the_previous_one_until_the_new_starts_and_holds():
    f = PlanFollower("uav1")
    assert f.current_roll(0.0) is None  # nothing to stream before the first plan
    assert f.set_plan(10.0, 1.0, [0.1, 0.2, 0.3])
    assert f.current_roll(9.5) == pytest.approx(0.1)  # started early, no earlier plan: its first roll
    assert f.current_roll(11.2) == pytest.approx(0.2)
    assert f.plan_steps_followed == 1  # the open-loop fallback got past the first step
    assert f.set_plan(12.0, 1.0, [-0.4, -0.5])  # a decision ready before its instant
    assert f.roll_at(11.9) == pytest.approx(0.2)  # the previous plan goes on until 12.0
    assert f.current_roll(12.5) == pytest.approx(-0.4)
    assert f.roll_at(14.0) is None  # exhausted: the vehicle's GUIDED timeout takes over
    f.hold(13.5)  # paused: the roll commanded now, whatever time it is later
    assert f.plan is None and f.current_roll(100.0) == pytest.approx(-0.5)
    assert not f.set_plan(20.0, 1.0, [0.1, float("nan")])  # refused
    assert f.plan is None
    f.reset()
    assert f.current_roll(100.0) is None


def test_link_constants_come_from_the_dialect_and_observers_share_one_protocol():
    from gcs_planner.adapters.observers import MqttObserver, Observer, ObserverBase, RerunObserver
    from gcs_planner.link.config import LinkConfig
    from gcs_planner.link.vehicle_link import ROLL_ONLY_TYPE_MASK
    from protocol.arduplane import MODE_GUIDED

    assert MODE_GUIDED == 15 and ROLL_ONLY_TYPE_MASK == 198
    assert (168, 2.0) in LinkConfig().rates_hz  # WIND is requested
    for cls in (MqttObserver, RerunObserver, ObserverBase):
        assert isinstance(object.__new__(cls), Observer), cls  # every member of the protocol
