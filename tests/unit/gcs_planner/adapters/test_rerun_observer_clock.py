"""The Rerun observer logs poses in sim-time order even when the fleet clock steps back.

The fleet clock extrapolates the last report at the estimated rate; a report that arrives
earlier than extrapolated sets it back a few milliseconds. Poses logged at such a moment went
back in time on every pose entity, and the merged demo recording then sometimes held an
unsorted ``/metrics/roll/2`` (tests/integration/test_gcs_observers.py checks ``rerun rrd
stats``). A clock that goes back by more than a second is a restarted vehicle: logged anew;
another vehicle's clock that became the reference behind the last pose (autopilots with their
own boot clocks) is not logged until it passes it.
"""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

from gcs_planner.adapters.observers import RerunObserver


class _Clock:
    def __init__(self, times: list[float]) -> None:
        self.times = list(times)
        self.rate = 1.0
        self.done = asyncio.Event()

    def now(self, wall: float) -> float:
        if len(self.times) > 1:
            return self.times.pop(0)
        self.done.set()
        return self.times[0]


class _Logger:
    def __init__(self) -> None:
        self.pose_times: list[float] = []

    def log_scenario(self, scenario: object) -> None:
        pass

    def log_event(self, t: float, text: str, level: str = "INFO") -> None:
        pass

    def log_uavs(self, t: float, uavs: object) -> None:
        self.pose_times.append(t)


def _station(clock: _Clock) -> SimpleNamespace:
    fleet = SimpleNamespace(reference_clock=lambda alive: clock, observations=lambda t, alive: ["uav"])
    return SimpleNamespace(scenario=None, links=[], fleet=fleet, alive=lambda: {1})


async def _poses(times: list[float]) -> list[float]:
    # now() is called twice per loop (transitions, then poses): each time value twice
    clock = _Clock([t for t in times for _ in range(2)])
    logger = _Logger()
    obs = RerunObserver(_station(clock), logger, pose_hz=5.0)  # type: ignore[arg-type]
    task = asyncio.create_task(obs.run())
    await asyncio.wait_for(clock.done.wait(), 30)
    task.cancel()
    try:
        await task
    except asyncio.CancelledError:
        pass
    return logger.pose_times


async def test_small_clock_steps_back_are_skipped_so_poses_stay_sorted() -> None:
    got = await _poses([10.0, 10.25, 10.22, 10.3, 10.46, 10.41, 10.5, 10.7])
    assert got == sorted(got) and got[0] == 10.0 and 10.46 in got, got
    assert 10.22 not in got and 10.41 not in got  # behind the last logged pose


async def test_a_restarted_clock_is_logged_from_its_new_time() -> None:
    got = await _poses([50.0, 50.3, 2.0, 2.1, 2.3])
    assert got[:2] == [50.0, 50.3] and got[2] == 2.0 and 2.3 in got, got


async def test_another_vehicles_clock_behind_the_last_pose_is_not_logged_until_it_passes() -> None:
    one, two = _Clock([20.0] * 2 + [20.3] * 2 + [20.6] * 2), _Clock([15.0 + 0.5 * k for k in range(24) for _ in range(2)])
    logger = _Logger()
    calls = {"n": 0}

    def reference(alive: object) -> _Clock:
        calls["n"] += 1
        return one if calls["n"] <= 3 else two  # vehicle 1 lost after three loops: vehicle 2's clock

    fleet = SimpleNamespace(reference_clock=reference, observations=lambda t, alive: ["uav"])
    obs = RerunObserver(SimpleNamespace(scenario=None, links=[], fleet=fleet, alive=lambda: {1}), logger,  # type: ignore[arg-type]
                        pose_hz=5.0)
    task = asyncio.create_task(obs.run())
    await asyncio.wait_for(two.done.wait(), 30)
    task.cancel()
    try:
        await task
    except asyncio.CancelledError:
        pass
    got = logger.pose_times
    assert got == sorted(got) and got[:3] == [20.0, 20.3, 20.6] and got[3] >= 20.8, got
