"""The ArduPlane overlay of a pointable scenario: ArduPilot's own mount as the camera's gimbal."""

from __future__ import annotations

from sim_vehicle.scenario import load_scenario
from tools.ardupilot.params import format_parameters, setup_from_scenario


def test_a_pointable_scenario_configures_the_mount_and_a_nadir_one_does_not() -> None:
    nadir = setup_from_scenario(load_scenario("downtown")).parameters()
    assert not [k for k in nadir if k.startswith(("MNT", "SERVO"))]  # the nadir overlay as it was
    p = setup_from_scenario(load_scenario("downtown-pointable")).parameters()
    assert {k: v for k, v in p.items() if k not in nadir} == {
        "MNT1_TYPE": 1, "MNT1_DEFLT_MODE": 0, "MNT1_RETRACT_Y": -90, "MNT1_NEUTRAL_Y": -90, "MNT1_PITCH_MIN": -90,
        "MNT1_PITCH_MAX": -30.0, "MNT1_YAW_MIN": -180, "MNT1_YAW_MAX": 180, "SERVO9_FUNCTION": 7,
        "SERVO10_FUNCTION": 6}
    assert {k: v for k, v in p.items() if k in nadir} == nadir
    text = format_parameters(p)
    assert "MNT1_TYPE 1\n" in text and "MNT1_PITCH_MAX -30\n" in text
