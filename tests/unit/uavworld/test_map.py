"""The map part of a scenario file: what the ground station reads (and nothing else)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_vehicle.scenario import ScenarioError, load_scenario, parse_scenario, scenario_to_toml
from uavworld.map import BUILTIN_SCENARIOS, CityMap, MapError, load_map, map_to_toml, parse_map

MAP_ONLY = """\
name = "real_city"

[origin]
lat_deg = 47.0
lon_deg = 8.0
alt_m = 400.0

[area]
x_min = 0.0
y_min = 0.0
x_max = 1000.0
y_max = 800.0

[sensor]
fov_half_angle_deg = 40.0

[[buildings]]
x_min = 200.0
y_min = 200.0
x_max = 300.0
y_max = 260.0
height = 50.0
"""


def test_a_map_only_file_loads_as_a_map(tmp_path):
    path = tmp_path / "real_city.toml"
    path.write_text(MAP_ONLY, encoding="utf-8")
    city = load_map(path)
    assert isinstance(city, CityMap)
    assert city.name == "real_city" and city.source == str(path)
    assert city.buildings.shape == (1, 5)
    assert city.footprint_radius_m == pytest.approx(200.0 * np.tan(np.radians(40.0)))
    # The map carries no truth at all: no wind, no target, no UAV starts.
    for secret in ("wind", "target", "uavs", "n_uavs"):
        assert not hasattr(city, secret)


def test_a_map_only_file_is_not_a_scenario(tmp_path):
    path = tmp_path / "real_city.toml"
    path.write_text(MAP_ONLY, encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"real_city.toml: key 'uavs'"):
        load_scenario(path)


@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_the_map_of_a_scenario_is_the_same_whoever_reads_it(name):
    sc = load_scenario(name)
    city = load_map(name)
    assert city.name == sc.map.name and city.area == sc.map.area and city.timing == sc.map.timing
    assert city.sensor == sc.map.sensor and city.vehicle == sc.map.vehicle
    np.testing.assert_array_equal(city.buildings, sc.map.buildings)


def test_map_to_toml_drops_the_truth_and_round_trips():
    sc = load_scenario("urban1")
    text = map_to_toml(sc.map)
    assert "[wind]" not in text and "[target]" not in text and "[[uavs]]" not in text
    city = parse_map(text, source="<rt>")
    assert city.area == sc.map.area and city.sensor == sc.map.sensor
    np.testing.assert_array_equal(city.buildings, sc.map.buildings)
    # and the whole scenario still round-trips through its own writer
    again = parse_scenario(scenario_to_toml(sc), source="<rt>")
    assert again.wind == sc.wind and again.target == sc.target and again.uavs == sc.uavs


def test_a_broken_map_names_file_and_key():
    bad = MAP_ONLY.replace("fov_half_angle_deg = 40.0", "fov_half_angle_deg = \"wide\"")
    with pytest.raises(MapError, match=r"city.toml: key 'sensor.fov_half_angle_deg': expected a number"):
        parse_map(bad, source="city.toml")
    with pytest.raises(MapError, match=r"nowhere.toml: no such scenario file"):
        load_map("nowhere.toml")
    with pytest.raises(MapError, match=r"x.toml: not valid TOML"):
        parse_map("[area\n", source="x.toml")


def test_the_ground_station_cannot_be_handed_the_truth():
    """The planner's factory takes a CityMap; the sim's Scenario is a different type."""
    from gcs_planner.planning.methods import default_config

    sc = load_scenario("urban1")
    cfg = default_config("cro", sc.map)
    # the target speed prior is the ground station's own setting, not the scenario's
    assert cfg.estimator.nominal_speed_mps == 15.0
    windy = parse_scenario(scenario_to_toml(sc).replace("[target]", "[target]\nspeed_mps = 3.0\n", 1)
                           .replace("speed_mps = 15.0\n", ""), source="<x>")
    assert windy.target.speed_mps == 3.0
    assert default_config("cro", windy.map) == cfg


def test_the_map_loader_rejects_unknown_keys_and_sections_with_the_nearest_known_one():
    typo = MAP_ONLY.replace("fov_half_angle_deg = 40.0", "fov_half_angle_deg = 40.0\nfov_half_angle_dge = 30.0")
    with pytest.raises(MapError) as err:
        parse_map(typo, source="my_city.toml")
    assert str(err.value) == ("my_city.toml: unknown key [sensor] fov_half_angle_dge "
                              "(did you mean fov_half_angle_deg?)")
    with pytest.raises(MapError) as err:
        parse_map(MAP_ONLY + "\n[gimbal]\npitch_deg = -90.0\n", source="my_city.toml")
    assert str(err.value).startswith("my_city.toml: unknown section [gimbal] (known sections: [origin], ")
    with pytest.raises(MapError, match=r"^my_city.toml: unknown section \[vehicles\] \(did you mean \[vehicle\]\?\)$"):
        parse_map(MAP_ONLY + "\n[vehicles]\naltitude_m = 150.0\n", source="my_city.toml")


def test_the_map_loader_lets_the_truth_sections_pass_unread():
    """The ground station reads the map; the truth's keys are the simulator's to check."""
    truth = "\n[wind]\neast_mps = 3.0\n\n[target]\nsped_mps = 3.0\n\n[[uavs]]\nx = 1.0\ny = 2.0\n"
    city, plain = parse_map(MAP_ONLY + truth, source="city.toml"), parse_map(MAP_ONLY, source="city.toml")
    for field in ("name", "origin", "area", "timing", "sensor", "vehicle"):
        assert getattr(city, field) == getattr(plain, field), field
    np.testing.assert_array_equal(city.buildings, plain.buildings)
    with pytest.raises(ScenarioError, match=r"unknown key \[target\] sped_mps \(did you mean speed_mps\?\)"):
        parse_scenario(MAP_ONLY + truth, source="city.toml")


@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_map_to_toml_round_trips_every_builtin(name):
    city = load_map(name)
    text = map_to_toml(city)
    assert text.count("\n[[buildings]]\n") == len(city.buildings)  # the documented layout, not inline
    again = parse_map(text, source="<rt>")
    for field in ("name", "origin", "area", "timing", "sensor", "vehicle"):
        assert getattr(again, field) == getattr(city, field), field
    np.testing.assert_array_equal(again.buildings, city.buildings)
