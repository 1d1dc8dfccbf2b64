"""The launch plan's hand-over altitudes: overlapping loiters are put in separate layers."""

from __future__ import annotations

import itertools
import math
import stat

import pytest

from tools.ardupilot.launch import LOITER_LAYER_M, plan_launch


@pytest.fixture
def fake_binary(tmp_path):
    path = tmp_path / "arduplane"
    path.write_text("#!/bin/sh\nexit 0\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return str(path)


@pytest.mark.parametrize("scenario", ["urban1", "urban2", "downtown", "dense", "windy"])
def test_no_two_loiters_in_one_layer_can_bring_their_planes_within_the_minimum_separation(scenario, fake_binary):
    plan = plan_launch(scenario, 3, arduplane=fake_binary)
    alts = plan.loiter_altitudes()
    clear = 2 * plan.setup.loiter_radius_m + plan.scenario.vehicle.min_separation_m
    base = plan.setup.altitude_m
    assert min(alts) == base and all((a - base) % LOITER_LAYER_M == 0 for a in alts)
    for (a, va), (b, vb) in itertools.combinations(zip(alts, plan.vehicles, strict=True), 2):
        if a == b:  # same layer: the circles must be far enough apart
            assert math.hypot(va.loiter_x_m - vb.loiter_x_m, va.loiter_y_m - vb.loiter_y_m) >= clear
    targets = plan.targets()
    assert [t.alt_m for t in targets] == alts


def test_downtown_needs_layers(fake_binary):
    plan = plan_launch("downtown", 3, arduplane=fake_binary)
    assert len(set(plan.loiter_altitudes())) > 1  # two of its start points are 158 m apart, R = 150 m
