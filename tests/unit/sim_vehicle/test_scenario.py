"""Scenario files: built-ins, TOML round trip, error messages, and the seeded generator."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sim_vehicle.scenario import (
    BUILTIN_SCENARIOS,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
    scenario_to_toml,
)
from tests.helpers.determinism import assert_same_outcome, check_seed_determinism
from tools.scenario_gen import FAMILIES, generate_family, generate_scenario, scenario_file_text
from tools.scenario_gen import main as scenario_gen_main

MINIMAL = """\
name = "tiny"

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

[target]
start_x = 500.0
start_y = 100.0

[[uavs]]
x = 100.0
y = 100.0
heading_deg = 90.0

[[buildings]]
x_min = 200.0
y_min = 200.0
x_max = 300.0
y_max = 260.0
height = 50.0

[[buildings]]
x_min = 600.0
y_min = 400.0
x_max = 650.0
y_max = 480.0
height = 80.0
"""


def assert_same(a: Scenario, b: Scenario) -> None:
    for field in ("name", "origin", "area", "timing", "sensor", "vehicle", "wind", "target", "uavs"):
        assert getattr(a, field) == getattr(b, field), field
    assert np.array_equal(a.buildings, b.buildings)


@pytest.mark.parametrize("name", ("urban1", "urban2"))  # the other built-ins: test_scenario_families.py
def test_builtins_have_the_papers_settings(name: str) -> None:
    sc = load_scenario(name)
    assert sc.name == name
    assert (sc.area.width_m, sc.area.height_m) == (1500.0, 1500.0)
    assert sc.buildings.shape == (30, 5)
    assert sc.n_uavs == 3
    v = sc.vehicle
    assert (v.airspeed_mps, v.altitude_m, v.roll_limit_deg, v.min_separation_m) == (30.0, 200.0, 45.0, 50.0)
    assert sc.target.speed_mps == 15.0
    assert (sc.timing.duration_s, sc.timing.sample_time_s) == (100.0, 1.0)
    assert sc.timing.physics_rate_hz >= 50.0
    assert sc.sensor.fov_half_angle_deg == 45.0
    assert sc.footprint_radius_m == pytest.approx(200.0)
    # Buildings are proper boxes inside the area, with the documented size ranges.
    b = sc.buildings
    assert np.all(b[:, 2] > b[:, 0]) and np.all(b[:, 3] > b[:, 1]) and np.all(b[:, 4] > 0)
    assert np.all(b[:, 0] >= sc.area.x_min) and np.all(b[:, 2] <= sc.area.x_max)
    assert np.all(b[:, 1] >= sc.area.y_min) and np.all(b[:, 3] <= sc.area.y_max)
    assert np.all((b[:, 2] - b[:, 0] >= 40 - 0.2) & (b[:, 2] - b[:, 0] <= 120 + 0.2))
    assert np.all((b[:, 4] >= 20 - 0.1) & (b[:, 4] <= 100 + 0.1))


def test_builtins_differ() -> None:
    a, b = load_scenario("urban1"), load_scenario("urban2")
    assert not np.array_equal(a.buildings, b.buildings)


@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_round_trip_builtin(name: str, tmp_path: Path) -> None:
    sc = load_scenario(name)
    again = parse_scenario(scenario_to_toml(sc), source="rt")
    assert_same(sc, again)
    path = tmp_path / "copy.toml"
    path.write_text(scenario_to_toml(sc), encoding="utf-8")
    from_file = load_scenario(path)
    assert_same(sc, from_file)
    assert from_file.source == str(path)


def test_downtown_pointable_is_downtown_with_the_pointable_camera() -> None:
    base, sc = load_scenario("downtown"), load_scenario("downtown-pointable")
    assert sc.sensor.pointable and sc.sensor.fov_half_angle_deg == 20.0
    assert (sc.sensor.max_tilt_deg, sc.sensor.slew_rate_dps, sc.sensor.max_range_m) == (60.0, 90.0, 600.0)
    same_sensor = replace(sc.sensor, fov_half_angle_deg=base.sensor.fov_half_angle_deg, gimbal="nadir")
    again = replace(sc, map=replace(sc.map, name=base.name, sensor=same_sensor))
    assert_same(base, again)


def test_round_trip_escapes_the_name() -> None:
    sc = parse_scenario(MINIMAL)
    odd = replace(sc, map=replace(sc.map, name='Zürich "old town" \\ 2'))
    again = parse_scenario(scenario_to_toml(odd))
    assert again.name == odd.name
    assert_same(odd, again)


def test_minimal_file_uses_documented_defaults(tmp_path: Path) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(MINIMAL, encoding="utf-8")
    sc = load_scenario(path)
    assert sc.name == "tiny"
    assert sc.timing.duration_s == 100.0 and sc.timing.physics_rate_hz == 50.0
    assert sc.vehicle.airspeed_mps == 30.0 and sc.vehicle.altitude_m == 200.0
    assert (sc.wind.east_mps, sc.wind.north_mps) == (0.0, 0.0)
    assert sc.sensor.tan_fov == pytest.approx(math.tan(math.radians(40.0)))
    assert sc.buildings.shape == (2, 5)
    assert_same(sc, parse_scenario(scenario_to_toml(sc)))
    # Without a name the file stem is used.
    path2 = tmp_path / "stem_name.toml"
    path2.write_text(MINIMAL.replace('name = "tiny"\n', ""), encoding="utf-8")
    assert load_scenario(path2).name == "stem_name"


BROKEN = [
    # (description, transform of MINIMAL, key expected in the message, words of the problem)
    ("bad toml", lambda s: s.replace("x_max = 1000.0", "x_max = = 1000"), None, "not valid TOML"),
    ("missing fov", lambda s: s.replace("fov_half_angle_deg = 40.0\n", ""),
     "sensor.fov_half_angle_deg", "missing"),
    ("string for number", lambda s: s.replace("lat_deg = 47.0", 'lat_deg = "47 N"'),
     "origin.lat_deg", "expected a number"),
    ("negative height", lambda s: s.replace("height = 80.0", "height = -5.0"),
     "buildings[1].height", "must be > 0"),
    ("x_max <= x_min in a building", lambda s: s.replace("x_max = 300.0", "x_max = 150.0"),
     "buildings[0].x_max", "greater than x_min"),
    ("missing origin", lambda s: s.replace("[origin]\nlat_deg = 47.0\nlon_deg = 8.0\nalt_m = 400.0\n", ""),
     "origin", "missing"),
    ("target start inside a building", lambda s: s.replace("start_y = 100.0", "start_y = 450.0")
     .replace("start_x = 500.0", "start_x = 620.0"), "target.start_x", "inside building 1"),
    ("missing sensor table", lambda s: s.replace("[sensor]\nfov_half_angle_deg = 40.0\n", ""),
     "sensor", "missing"),
    ("fov out of range", lambda s: s.replace("fov_half_angle_deg = 40.0", "fov_half_angle_deg = 95.0"),
     "sensor.fov_half_angle_deg", "must be <="),
    ("no uavs", lambda s: s.replace("[[uavs]]\nx = 100.0\ny = 100.0\nheading_deg = 90.0\n", ""),
     "uavs", "at least one"),
    ("negative route seed", lambda s: s.replace("start_x = 500.0", "route_seed = -3\nstart_x = 500.0"),
     "target.route_seed", "must be >= 0"),
    ("physics too slow", lambda s: s + "\n[timing]\nphysics_rate_hz = 10.0\n",
     "timing.physics_rate_hz", "must be >= 50"),
]


@pytest.mark.parametrize("desc, transform, key, problem", BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_file_names_file_key_and_problem(desc, transform, key, problem, tmp_path: Path) -> None:
    text = transform(MINIMAL)
    assert text != MINIMAL, desc
    path = tmp_path / "broken.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert str(path) in msg
    if key is not None:
        assert f"'{key}'" in msg
    assert problem in msg


def test_bad_toml_message_points_at_the_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text(MINIMAL.replace("x_max = 1000.0", "x_max = = 1000"), encoding="utf-8")
    line = MINIMAL.splitlines().index("x_max = 1000.0") + 1
    with pytest.raises(ScenarioError, match=rf"line {line}\b"):
        load_scenario(path)


def test_missing_file_and_unknown_builtin(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match="urban1"):  # lists the built-ins
        load_scenario("urban9")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path)  # a directory


def test_generator_is_seeded_and_loadable(tmp_path: Path) -> None:
    check_seed_determinism(lambda seed: scenario_to_toml(generate_scenario(seed)), 5, other_seed=6)
    out1, out2 = tmp_path / "g1.toml", tmp_path / "g2.toml"

    def written(out: Path) -> bytes:
        assert scenario_gen_main(["--seed", "5", "--out", str(out)]) == 0
        return out.read_bytes()

    assert_same_outcome(lambda: written(out1), lambda: written(out2), names=(out1.name, out2.name))
    sc = load_scenario(out1)
    assert_same(sc, generate_scenario(5))
    assert sc.buildings.shape == (30, 5) and sc.n_uavs == 3
    # Buildings never overlap and keep the 20 m street margin.
    b = sc.buildings
    for i in range(len(b)):
        for j in range(i + 1, len(b)):
            gap_x = max(b[j, 0] - b[i, 2], b[i, 0] - b[j, 2])
            gap_y = max(b[j, 1] - b[i, 3], b[i, 1] - b[j, 3])
            assert max(gap_x, gap_y) >= 20.0 - 0.2
    # UAVs start within 300 m of the target start and at least 100 m apart.
    t = np.array([sc.target.start_x, sc.target.start_y])
    u = np.array([[s.x, s.y] for s in sc.uavs])
    assert np.all(np.linalg.norm(u - t, axis=1) <= 300.0 + 0.2)
    d = np.linalg.norm(u[:, None] - u[None], axis=-1)
    assert np.all(d[np.triu_indices(3, 1)] >= 100.0 - 0.2)


def test_generator_options(tmp_path: Path) -> None:
    out = tmp_path / "small.toml"
    assert scenario_gen_main(["--seed", "3", "--out", str(out), "--buildings", "5", "--uavs", "6",
                              "--size", "1000", "--fov", "30"]) == 0
    sc = load_scenario(out)
    assert sc.buildings.shape == (5, 5) and sc.n_uavs == 6
    assert sc.area.width_m == 1000.0 and sc.sensor.fov_half_angle_deg == 30.0


UNKNOWN = [
    # (description, transform of MINIMAL, the message's tail)
    ("typo beside the real key", lambda s: s.replace("fov_half_angle_deg = 40.0",
                                                     "fov_half_angle_deg = 40.0\nfov_half_angle_dge = 30.0"),
     "unknown key [sensor] fov_half_angle_dge (did you mean fov_half_angle_deg?)"),
    ("typo instead of a required key", lambda s: s.replace("fov_half_angle_deg", "fov_half_angle_dge"),
     "unknown key [sensor] fov_half_angle_dge (did you mean fov_half_angle_deg?)"),
    ("typo in a truth section", lambda s: s.replace("start_y = 100.0", "start_y = 100.0\nspeed_mpss = 3.0"),
     "unknown key [target] speed_mpss (did you mean speed_mps?)"),
    ("typo in an array of tables", lambda s: s.replace("height = 80.0", "hieght = 80.0"),
     "unknown key [[buildings]] #2 hieght (did you mean height?)"),
    ("typo in a [[uavs]] table", lambda s: s.replace("heading_deg = 90.0", "heading = 90.0"),
     "unknown key [[uavs]] #1 heading (did you mean heading_deg?)"),
    ("unknown key, nothing near", lambda s: s.replace("alt_m = 400.0", "alt_m = 400.0\nzoom = 2"),
     "unknown key [origin] zoom (known keys: lat_deg, lon_deg, alt_m)"),
    ("unknown top-level key", lambda s: s.replace('name = "tiny"', 'name = "tiny"\nnmae = "x"'),
     "unknown key nmae (did you mean name?)"),
    ("unknown section", lambda s: s + "\n[sensr]\nnoise_std_m = 1.0\n",
     "unknown section [sensr] (did you mean [sensor]?)"),
    ("unknown truth section", lambda s: s + "\n[wnd]\neast_mps = 1.0\n",
     "unknown section [wnd] (did you mean [wind]?)"),
    ("unknown array of tables", lambda s: s.replace("[[uavs]]", "[[uav]]"),
     "unknown section [[uav]] (did you mean [[uavs]]?)"),
]


@pytest.mark.parametrize("desc, transform, tail", UNKNOWN, ids=[u[0] for u in UNKNOWN])
def test_unknown_keys_and_sections_name_file_key_and_the_nearest_known_one(desc, transform, tail,
                                                                          tmp_path: Path) -> None:
    text = transform(MINIMAL)
    assert text != MINIMAL, desc
    path = tmp_path / "my_city.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value) == f"{path}: {tail}"


def test_a_clean_file_with_every_documented_key_loads(tmp_path: Path) -> None:
    every = MINIMAL.replace("[sensor]\n", "[timing]\nduration_s = 50.0\nsample_time_s = 0.5\n"
                            "physics_rate_hz = 100.0\n\n[vehicle]\nairspeed_mps = 25.0\naltitude_m = 150.0\n"
                            "roll_limit_deg = 40.0\nroll_time_constant_s = 0.3\nroll_rate_limit_dps = 80.0\n"
                            "min_separation_m = 40.0\n\n[wind]\neast_mps = 1.0\nnorth_mps = 2.0\n"
                            "estimate_noise_mps = 0.3\nestimate_settle_s = 4.0\n\n[sensor]\n"
                            "noise_std_m = 3.0\nreport_rate_hz = 4.0\n")
    every = every.replace("[target]\n", '[target]\nspeed_mps = 12.0\nroute_seed = 4\nstreet_margin_m = 8.0\n'
                          'min_leg_m = 120.0\nmax_leg_m = 400.0\nbehaviour = "evasive"\nspeed_min_mps = 5.0\n'
                          'speed_max_mps = 18.0\nspeed_hold_s = 6.0\nstop_probability = 0.1\nstop_s = 4.0\n'
                          'uturn_probability = 0.2\n')
    path = tmp_path / "every.toml"
    path.write_text(every, encoding="utf-8")
    sc = load_scenario(path)
    assert sc.timing.physics_rate_hz == 100.0 and sc.vehicle.min_separation_m == 40.0
    assert sc.wind.estimate_settle_s == 4.0 and sc.sensor.report_rate_hz == 4.0
    assert sc.target.behaviour == "evasive" and sc.target.uturn_probability == 0.2
    assert_same(sc, parse_scenario(scenario_to_toml(sc)))


@pytest.mark.parametrize("family", FAMILIES)
def test_generated_files_round_trip_through_the_writer(family: str, tmp_path: Path) -> None:
    for seed in (0, 3):
        sc = generate_family(family, seed, name=f"{family}-m{seed}")
        text = scenario_file_text(sc, f"python -m tools.scenario_gen --family {family} --seed {seed}")
        assert text.startswith("# cotrack scenario generated by: python -m tools.scenario_gen")
        # The documented layout: one [[buildings]] / [[uavs]] table each, after the sections.
        assert text.count("\n[[buildings]]\n") == len(sc.buildings)
        assert text.count("\n[[uavs]]\n") == sc.n_uavs
        path = tmp_path / f"{family}-{seed}.toml"
        path.write_text(text, encoding="utf-8")
        assert_same(sc, load_scenario(path))
        assert_same(sc, parse_scenario(scenario_to_toml(sc)))
