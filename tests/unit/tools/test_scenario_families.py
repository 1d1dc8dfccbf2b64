"""Scenario families of tools.scenario_gen: documented parameters, measured cover, built-ins."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim_vehicle.scenario import Area, load_scenario, scenario_to_toml
from sim_vehicle.world import World
from tests.helpers.determinism import assert_identical
from tools.scenario_gen import FAMILIES, generate_family, ground_cover, main
from uavworld.map import BUILTIN_SCENARIOS, load_map

SEEDS = range(5)


@pytest.mark.parametrize("family", FAMILIES)
def test_family_files_load_everywhere_and_carry_a_route(family: str, tmp_path: Path, capsys) -> None:
    for seed in (0, 7):
        path = tmp_path / f"{family}{seed}.toml"
        assert main(["--family", family, "--seed", str(seed), "--out", str(path)]) == 0
        assert "ground cover" in capsys.readouterr().out
        sc = load_scenario(path)
        city = load_map(path)
        assert np.array_equal(city.buildings, sc.buildings) and city.sensor == sc.sensor
        assert sc.name == f"{family}{seed}" or (family == "sparse" and sc.name == f"random{seed}")
        assert "ground cover" in path.read_text(encoding="utf-8").splitlines()[1]
        world = World(sc, seed=seed)
        pos, _ = world.route.state_at(100.0)
        assert sc.area.x_min <= pos[0] <= sc.area.x_max
        # The same arguments give the same file.
        again = tmp_path / "again.toml"
        main(["--family", family, "--seed", str(seed), "--out", str(again)])
        assert_identical(path.read_bytes(), again.read_bytes(), what=f"{family} seed {seed} written again")


def test_documented_cover_heights_camera_wind_and_target() -> None:
    for seed in SEEDS:
        sparse = generate_family("sparse", seed)
        alt = sparse.vehicle.altitude_m
        assert 0.06 <= ground_cover(sparse.buildings, sparse.area) <= 0.11
        assert sparse.buildings.shape == (30, 5) and sparse.buildings[:, 4].max() <= 100.0 + 0.1

        dense = generate_family("dense", seed)
        assert dense.buildings.shape == (60, 5)
        assert 0.13 <= ground_cover(dense.buildings, dense.area) <= 0.20
        assert dense.buildings[:, 4].min() >= 0.55 * alt - 0.1 and dense.buildings[:, 4].max() <= 0.9 * alt + 0.1

        town = generate_family("downtown", seed)
        assert 0.30 <= ground_cover(town.buildings, town.area) <= 0.40
        h = town.buildings[:, 4]
        assert h.max() <= 0.9 * alt + 0.1 and np.count_nonzero(h > 0.6 * alt) >= 10

        narrow = generate_family("narrow", seed)
        assert 31.0 <= narrow.sensor.fov_half_angle_deg <= 35.0
        assert 120.0 <= narrow.footprint_radius_m <= 140.0

        windy = generate_family("windy", seed)
        assert 8.0 - 0.01 <= math.hypot(windy.wind.east_mps, windy.wind.north_mps) <= 10.0 + 0.01
        assert windy.target.speed_mps == 20.0

        evasive = generate_family("evasive", seed)
        assert evasive.target.behaviour == "evasive" and evasive.target.stop_probability == 0.2
        # The families derived from sparse share its city and starts for the same seed.
        for sc in (narrow, windy, evasive):
            assert np.array_equal(sc.buildings, sparse.buildings) and sc.uavs == sparse.uavs
            assert (sc.target.start_x, sc.target.start_y) == (sparse.target.start_x, sparse.target.start_y)


def test_sparse_seeds_1_and_2_are_the_papers_builtins() -> None:
    for seed in (1, 2):
        a = generate_family("sparse", seed, name=f"urban{seed}")
        assert scenario_to_toml(a) == scenario_to_toml(load_scenario(f"urban{seed}"))


@pytest.mark.parametrize("family", FAMILIES)
def test_builtin_of_each_family_is_its_seed_0(family: str) -> None:
    assert family in BUILTIN_SCENARIOS
    assert scenario_to_toml(load_scenario(family)) == scenario_to_toml(generate_family(family, 0, name=family))


def test_ground_cover_is_the_exact_union() -> None:
    area = Area(0.0, 0.0, 100.0, 100.0)
    boxes = np.array([[0, 0, 50, 50, 10], [25, 25, 75, 75, 10], [90, 90, 120, 120, 10]], dtype=float)
    # 2500 + 2500 - 625 overlap + 100 inside the area (the rest is outside)
    assert ground_cover(boxes, area) == pytest.approx((2500 + 2500 - 625 + 100) / 10_000)
    assert ground_cover(np.zeros((0, 5)), area) == 0.0


def test_options_that_do_not_apply_are_refused(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        main(["--family", "downtown", "--seed", "0", "--buildings", "10", "--out", str(tmp_path / "x.toml")])
    with pytest.raises(SystemExit):
        main(["--family", "suburb", "--seed", "0", "--out", str(tmp_path / "x.toml")])
    # The old flags still work (and override the family's values).
    assert main(["--family", "dense", "--seed", "0", "--buildings", "20", "--fov", "40",
                 "--out", str(tmp_path / "d.toml")]) == 0
    sc = load_scenario(tmp_path / "d.toml")
    assert sc.buildings.shape == (20, 5) and sc.sensor.fov_half_angle_deg == 40.0
