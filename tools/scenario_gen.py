"""Generate random urban scenarios in cotrack's public TOML format (seeded), by family.

Usage::

    python -m tools.scenario_gen [--family NAME] --seed K --out FILE
        [--name NAME] [--buildings N] [--uavs 3] [--size 1500] [--fov DEG]

Every family shares the base layout of ``docs/method.md`` §6 ([ours] where the paper is
silent): a square area (``--size``, 1.5 km), flight altitude 200 m, airspeed 30 m/s, a target
start on the free ground the target can drive (the centre third of the area, in the main
connected part of the street network, :func:`sim_vehicle.free_ground.free_ground`), and
``--uavs`` UAVs within 300 m of it, at least 100 m apart, random headings. Ground cover is
the share of the area under buildings (exact union of the boxes); it is measured and
printed for every file and written in its header.

Families (``--family``, default ``sparse``):

``sparse``
    ~8 % cover: 30 boxes (``--buildings``) with sides U[40, 120] m and heights U[20, 100] m,
    no overlap with a 20 m street margin; camera half angle 45 deg (footprint radius 200 m);
    no wind; steady 15 m/s target. The built-ins ``urban1`` and ``urban2`` are seeds 1 and 2.
``dense``
    ~17 % cover: twice the boxes (60) of the same sides, heights U[110, 180] m (0.55-0.9 of
    the altitude: well above half of it); otherwise as ``sparse``.
``downtown``
    30-40 % cover: a street grid; streets 46 m wide (avenues 60 m with probability 0.3), blocks
    U[85, 125] m per side, 5 % of blocks left open (squares); a block is split into 1-4
    buildings by alleys of U[6, 12] m (too narrow to drive); heights U[25, 90] m, towers
    (probability 0.25) U[120, 180] m, i.e. up to 0.9 x altitude. ``--buildings`` does not apply.
``oldtown``
    A ``downtown`` street grid as narrow as real city centres: every street U[20, 30] m wide,
    blocks U[60, 100] m, otherwise (squares, alleys, heights, towers) as ``downtown``; the
    target keeps a ``street_margin_m`` of 7.5 m (its narrowest streets are 2 x 7.5 + 5 m wide,
    the narrowest the route generator drives, :func:`sim_vehicle.free_ground.free_ground`).
``narrow``
    The ``sparse`` city of the same seed with a camera half angle U[31, 35] deg (footprint
    radius 120-140 m at 200 m).
``windy``
    The ``sparse`` city of the same seed with a steady wind of U[8, 10] m/s from a uniform
    direction (``[wind]``, truth) and a 20 m/s target.
``evasive``
    The ``sparse`` city of the same seed with an evasive target (``[target] behaviour =
    "evasive"``, :mod:`sim_vehicle.target`): speeds U[5, 20] m/s held ~8 s, stops (probability
    0.2, ~5 s), U-turns (probability 0.3) and otherwise the sharpest of 4 turns, legs 100-300 m.

The map, target start and UAV starts of ``sparse`` and of the three families derived from it
come from ``default_rng(seed)``; a family's own draws (camera, wind) come from
``default_rng([seed, 1])``, so for one seed the four files share the city and differ only in
what the family changes. ``dense``, ``downtown`` and ``oldtown`` use ``default_rng(seed)`` for
their own city. The same arguments always give the same file.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from sim_vehicle.free_ground import free_ground
from sim_vehicle.scenario import (
    Area,
    CityMap,
    Origin,
    Scenario,
    SensorConfig,
    TargetConfig,
    TimingConfig,
    UavStart,
    VehicleConfig,
    WindConfig,
    parse_scenario,
    scenario_to_toml,
)
from tools import cli
from uavworld.arrays import F64
from uavworld.camera import pointable_reach_m
from uavworld.visibility import TARGET_HEIGHT_M

__all__ = ["FAMILIES", "generate_family", "generate_scenario", "ground_cover", "main"]

FAMILIES = ("sparse", "dense", "downtown", "narrow", "windy", "evasive", "oldtown")
_SPARSE_BASED = ("sparse", "narrow", "windy", "evasive")
_STREET_M = 10.0  # the target's default street margin
_OLDTOWN_STREET_M = 7.5  # the old town's: its 20 m streets are 2 x 7.5 + 5 m wide
_OLDTOWN_BLOCK_M = (60.0, 100.0)

def ground_cover(buildings: F64, area: Area) -> float:
    """Share of ``area`` covered by the union of the boxes (exact, overlaps counted once)."""
    b = np.asarray(buildings, dtype=np.float64).reshape(-1, 5)
    if b.shape[0] == 0:
        return 0.0
    x0 = np.clip(b[:, 0], area.x_min, area.x_max)
    x1 = np.clip(b[:, 2], area.x_min, area.x_max)
    y0 = np.clip(b[:, 1], area.y_min, area.y_max)
    y1 = np.clip(b[:, 3], area.y_min, area.y_max)
    xs = np.unique(np.r_[x0, x1])
    ys = np.unique(np.r_[y0, y1])
    covered = np.zeros((xs.size - 1, ys.size - 1), dtype=bool)
    for a, c, e, f in zip(x0, x1, y0, y1, strict=True):
        covered[np.searchsorted(xs, a):np.searchsorted(xs, c), np.searchsorted(ys, e):np.searchsorted(ys, f)] = True
    cell = np.outer(np.diff(xs), np.diff(ys))
    return float((cell * covered).sum() / (area.width_m * area.height_m))


def _boxes(rng: np.random.Generator, area: Area, count: int, margin: float,
           heights: tuple[float, float] = (20.0, 100.0)) -> F64:
    """Random non-overlapping boxes (sides U[40, 120] m) keeping ``margin`` between them."""
    boxes: list[list[float]] = []
    tries = 0
    while len(boxes) < count:
        tries += 1
        if tries > 100_000:
            raise RuntimeError(f"could not place {count} buildings without overlap")
        w, h = rng.uniform(40.0, 120.0, size=2)
        x0 = rng.uniform(area.x_min + margin, area.x_max - margin - w)
        y0 = rng.uniform(area.y_min + margin, area.y_max - margin - h)
        cand = [x0, y0, x0 + w, y0 + h]
        ok = all(
            cand[0] >= b[2] + margin or cand[2] <= b[0] - margin or cand[1] >= b[3] + margin or cand[3] <= b[1] - margin
            for b in boxes
        )
        if ok:
            boxes.append(cand + [float(rng.uniform(*heights))])
    return np.round(np.array(boxes), 1).reshape(-1, 5)


def _downtown_street(rng: np.random.Generator) -> float:
    """Width of a downtown street: 46 m, an avenue of 60 m with probability 0.3."""
    return 60.0 if rng.uniform() < 0.3 else 46.0


def _oldtown_street(rng: np.random.Generator) -> float:
    """Width of an old-town street: U[20, 30] m."""
    return round(float(rng.uniform(20.0, 30.0)), 1)


def _street_lines(rng: np.random.Generator, lo: float, hi: float, street: Callable[[np.random.Generator], float]
                  = _downtown_street, block: tuple[float, float] = (85.0, 125.0)) -> list[tuple[float, float]]:
    """(start, end) of the blocks along one axis: streets and blocks alternate from the edge."""
    blocks: list[tuple[float, float]] = []
    x = lo + street(rng)
    while True:
        size = float(rng.uniform(*block))
        width = street(rng)
        if x + size + 46.0 > hi:
            break
        blocks.append((x, x + size))
        x += size + width
    return blocks


def _split_block(rng: np.random.Generator, box: list[float], parts: int) -> list[list[float]]:
    """Split a block into ``parts`` buildings by alleys of U[6, 12] m across its longer side."""
    out = [box]
    while len(out) < parts:
        k = int(np.argmax([(b[2] - b[0]) * (b[3] - b[1]) for b in out]))
        x0, y0, x1, y1 = out.pop(k)
        alley = float(rng.uniform(6.0, 12.0))
        axis = 0 if (x1 - x0) >= (y1 - y0) else 1
        lo, hi = (x0, x1) if axis == 0 else (y0, y1)
        cut = lo + (hi - lo - alley) * float(rng.uniform(0.35, 0.65))
        if axis == 0:
            out += [[x0, y0, cut, y1], [cut + alley, y0, x1, y1]]
        else:
            out += [[x0, y0, x1, cut], [x0, cut + alley, x1, y1]]
    return out


def _downtown(rng: np.random.Generator, area: Area, altitude_m: float, oldtown: bool = False) -> F64:
    rows = []
    street, block = (_oldtown_street, _OLDTOWN_BLOCK_M) if oldtown else (_downtown_street, (85.0, 125.0))
    for x0, x1 in _street_lines(rng, area.x_min, area.x_max, street, block):
        for y0, y1 in _street_lines(rng, area.y_min, area.y_max, street, block):
            if rng.uniform() < 0.05:
                continue  # an open square
            for b in _split_block(rng, [x0, y0, x1, y1], int(rng.integers(1, 5))):
                tower = rng.uniform() < 0.25
                h = rng.uniform(0.6 * altitude_m, 0.9 * altitude_m) if tower else rng.uniform(25.0, 90.0)
                rows.append(b + [float(h)])
    return np.round(np.array(rows), 1).reshape(-1, 5)


def _starts(rng: np.random.Generator, area: Area, boxes: F64, n_uavs: int,
            margin: float = _STREET_M) -> tuple[F64, list[UavStart]]:
    """Target start (centre third, free, on the main street network) and UAV starts."""
    ground = free_ground(area, boxes, margin)
    main = ground.largest_component
    share = ground.sizes[main] / max(ground.n_free, 1)

    def free(p: F64) -> bool:
        s = margin
        return not any(b[0] - s <= p[0] <= b[2] + s and b[1] - s <= p[1] <= b[3] + s for b in boxes)

    lo = np.array([area.x_min + area.width_m / 3, area.y_min + area.height_m / 3])
    hi = np.array([area.x_min + 2 * area.width_m / 3, area.y_min + 2 * area.height_m / 3])
    for _ in range(100_000):
        t0 = rng.uniform(lo, hi, size=2).round(1)
        if free(t0) and share >= 0.5 and ground.labels[ground.entry_cell(t0)] == main:
            break
    else:
        raise RuntimeError("no target start on the main street network in the centre third")
    uavs: list[UavStart] = []
    while len(uavs) < n_uavs:
        r = 300.0 * math.sqrt(rng.uniform())
        a = rng.uniform(0, 2 * math.pi)
        p = t0 + r * np.array([math.cos(a), math.sin(a)])
        if all(math.hypot(p[0] - u.x, p[1] - u.y) >= 100.0 for u in uavs):
            uavs.append(UavStart(round(float(p[0]), 1), round(float(p[1]), 1), round(float(rng.uniform(0, 360)), 1)))
    return t0, uavs


def generate_family(
    family: str,
    seed: int,
    name: str | None = None,
    *,
    n_uavs: int = 3,
    size_m: float = 1500.0,
    n_buildings: int | None = None,
    fov_half_angle_deg: float | None = None,
) -> Scenario:
    """A random scenario of ``family`` (module docstring); same arguments, same scenario.

    ``n_buildings`` and ``fov_half_angle_deg`` override the family's values (``n_buildings``
    does not apply to ``downtown``).

    Raises:
        ValueError: unknown family or an option that does not apply.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown scenario family {family!r}; known: {', '.join(FAMILIES)}")
    if family in ("downtown", "oldtown") and n_buildings is not None:
        raise ValueError(f"--buildings does not apply to the {family} family (its blocks set the count)")
    rng = np.random.default_rng(seed)
    extra = np.random.default_rng([seed, 1])
    area = Area(0.0, 0.0, size_m, size_m)
    vehicle = VehicleConfig()
    margin = _OLDTOWN_STREET_M if family == "oldtown" else _STREET_M
    if family in ("downtown", "oldtown"):
        boxes = _downtown(rng, area, vehicle.altitude_m, oldtown=family == "oldtown")
    elif family == "dense":
        boxes = _boxes(rng, area, 60 if n_buildings is None else n_buildings, 20.0, (110.0, 180.0))
    else:
        boxes = _boxes(rng, area, 30 if n_buildings is None else n_buildings, 20.0)
    t0, uavs = _starts(rng, area, boxes, n_uavs, margin)
    fov = 45.0
    if family == "narrow":
        fov = round(float(extra.uniform(31.0, 35.0)), 1)
    if fov_half_angle_deg is not None:
        fov = fov_half_angle_deg
    wind = WindConfig()
    target = TargetConfig(route_seed=int(seed), start_x=float(t0[0]), start_y=float(t0[1]))
    if family == "oldtown":
        target = replace(target, street_margin_m=margin)
    if family == "windy":
        speed, heading = float(extra.uniform(8.0, 10.0)), float(extra.uniform(0.0, 2 * math.pi))
        wind = WindConfig(east_mps=round(speed * math.sin(heading), 2), north_mps=round(speed * math.cos(heading), 2))
        target = replace(target, speed_mps=20.0)
    elif family == "evasive":
        target = replace(target, behaviour="evasive", min_leg_m=100.0, max_leg_m=300.0, speed_min_mps=5.0,
                         speed_max_mps=20.0, speed_hold_s=8.0, stop_probability=0.2, stop_s=5.0,
                         uturn_probability=0.3)
    city = CityMap(
        name=name or (f"random{seed}" if family == "sparse" else f"{family}{seed}"),
        origin=Origin(47.397742, 8.545594, 488.0),
        area=area,
        timing=TimingConfig(),
        sensor=SensorConfig(fov_half_angle_deg=fov),
        vehicle=vehicle,
        buildings=boxes,
    )
    sc = Scenario(map=city, wind=wind, target=target, uavs=tuple(uavs))
    # Round-trip through the public parser so a generated file is always loadable.
    return parse_scenario(scenario_to_toml(sc), source=f"generated({family}, seed={seed})")


def generate_scenario(
    seed: int,
    name: str | None = None,
    n_buildings: int = 30,
    n_uavs: int = 3,
    size_m: float = 1500.0,
    fov_half_angle_deg: float = 45.0,
) -> Scenario:
    """A ``sparse`` scenario (the original generator's signature)."""
    return generate_family("sparse", seed, name, n_uavs=n_uavs, size_m=size_m, n_buildings=n_buildings,
                           fov_half_angle_deg=fov_half_angle_deg)


def _reach(sc: Scenario) -> float:
    """The pointed gimbal's reach at the map's altitude, m (uavworld.camera.pointable_reach_m)."""
    s = sc.sensor
    return float(pointable_reach_m(sc.vehicle.altitude_m - TARGET_HEIGHT_M, s.half_angle_rad, s.max_tilt_rad,
                                   s.max_range_m))


def describe(sc: Scenario) -> str:
    """One line: buildings, cover, heights, footprint, wind, target."""
    b = sc.buildings
    wind = math.hypot(sc.wind.east_mps, sc.wind.north_mps)
    hmax = float(b[:, 4].max()) if len(b) else 0.0
    s = sc.sensor
    camera = (f"pointable gimbal ({s.fov_half_angle_deg:g} deg cone, tilt {s.max_tilt_deg:g} deg, range "
              f"{s.max_range_m:g} m: reach {_reach(sc):.0f} m)" if s.pointable
              else f"footprint radius {sc.footprint_radius_m:.0f} m")
    return (f"{len(b)} buildings, ground cover {100 * ground_cover(b, sc.area):.1f} %, tallest {hmax:.0f} m "
            f"({hmax / sc.vehicle.altitude_m:.2f} x altitude), {camera}, "
            f"wind {wind:.1f} m/s, target {sc.target.behaviour} {sc.target.speed_mps:g} m/s, {sc.n_uavs} UAVs")


def scenario_file_text(sc: Scenario, command: str) -> str:
    """The file's text: a header (command, description) and the scenario TOML."""
    header = (
        f"# cotrack scenario generated by: {command}\n"
        f"# {describe(sc)}\n"
        "# Local ENU frame in metres (x east, y north, z up, ground z = 0); headings deg from north, clockwise.\n"
        "# Families and their parameters: tools/scenario_gen.py (docs/method.md section 6 for the base layout).\n"
    )
    return header + scenario_to_toml(sc)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.scenario_gen`` with ``argv``: write one scenario file."""
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("--family", default="sparse", choices=FAMILIES, help="scenario family (default sparse)")
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--out", type=Path, required=True, help="output .toml path ('-' for stdout)")
    ap.add_argument("--name", default=None)
    ap.add_argument("--buildings", type=int, default=None, help="building count (sparse 30, dense 60)")
    ap.add_argument("--uavs", type=int, default=3)
    ap.add_argument("--size", type=float, default=1500.0, help="side of the square area, m")
    ap.add_argument("--fov", type=float, default=None, help="camera half angle, deg (default: the family's)")
    args = ap.parse_args(argv)
    if args.seed < 0:
        ap.error("--seed must be >= 0")
    try:
        sc = generate_family(args.family, args.seed, args.name, n_uavs=args.uavs, size_m=args.size,
                             n_buildings=args.buildings, fov_half_angle_deg=args.fov)
    except (ValueError, RuntimeError) as exc:
        ap.error(str(exc))
    cmd = f"python -m tools.scenario_gen --family {args.family} --seed {args.seed} --uavs {args.uavs} --size {args.size:g}"
    cmd += "".join(f" --{k} {v}" for k, v in (("name", args.name), ("buildings", args.buildings), ("fov", args.fov))
                   if v is not None)
    text = scenario_file_text(sc, cmd)
    if str(args.out) == "-":
        sys.stdout.write(text)
    else:
        args.out.write_text(text, encoding="utf-8")
        print(f"wrote {args.out}: {sc.name}: {describe(sc)}")
    return 0


if __name__ == "__main__":
    cli.run(main)
