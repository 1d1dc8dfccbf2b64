"""Run the (pure, CPU-heavy) planner off the event loop: a worker thread or a worker process.

``kind="process"`` (the default of ``gcs-planner``) keeps the planner in one spawned worker
process: its state (target estimator, warm start) lives there, each decision ships the few
:class:`UavObs`/:class:`TargetFix` in and one :class:`Decision` out (about a millisecond), and
the ground station's event loop never competes with the solver for the GIL. ``kind="thread"``
runs it in one worker thread of the same process (no start-up cost; the loop then shares the
GIL with the solver's Python parts). The two compared: docs/results/design-notes.md.
"""

from __future__ import annotations

import asyncio
import copy
import dataclasses
import enum
import math
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from gcs_planner.contract import Decision, TargetFix, UavObs
from gcs_planner.planning.config_overrides import Overrides, apply_overrides
from uavworld.map import CityMap
from uavworld.seeding import planner_rng

if TYPE_CHECKING:  # the planners are imported in the worker only (numba stays out of the event loop's process)
    from gcs_planner.planning.lgvf import LgvfPlanner
    from gcs_planner.planning.rhc import RhcPlanner

__all__ = ["PlannerWorker", "planner_config", "process_start_mono"]

#: The planner of this (worker) process or thread host, keyed by host id.
_PLANNERS: dict[int, RhcPlanner | LgvfPlanner] = {}
#: ``time.monotonic()`` at the warm-up's steps in this worker (:func:`_warm_marks`).
_WARM_MARKS: dict[str, float] = {}
#: this worker's CPU seconds (``time.process_time()``, the whole process) at the warm-up's end
_WARM_CPU: dict[str, float] = {}
#: Planners the warm-up built ahead of the first decision, keyed by host id, with their
#: (method, map source, seed, max_evals, overrides): :func:`_build` takes one that matches.
_READY: dict[int, tuple[tuple[str, str, int, int | None, Overrides], RhcPlanner | LgvfPlanner]] = {}

_T = TypeVar("_T")


def planner_config(method: str, scenario: CityMap, max_evals: int | None, overrides: Overrides = ()) -> Any:
    """The planner's config: the method's default for the map, ``overrides`` (``--set``), then ``max_evals``.

    Raises:
        ValueError: an unknown key or a value that does not convert (naming it).
    """
    from gcs_planner.planning.methods import default_config

    cfg = apply_overrides(default_config(method, scenario), overrides, method)
    if max_evals is not None:
        cfg = dataclasses.replace(cfg, max_evals=max_evals)
    return cfg


def _make(method: str, scenario: CityMap, seed: int, max_evals: int | None,
          guard_s: float | None, overrides: Overrides = ()) -> RhcPlanner | LgvfPlanner:
    from gcs_planner.planning.methods import make_planner

    cfg = dataclasses.replace(planner_config(method, scenario, max_evals, overrides), max_time_s=guard_s)
    rng = planner_rng(seed)  # child 1 of the run seed (uavworld.seeding), as in-process
    return make_planner(method, scenario, rng, cfg)


def _check(method: str, scenario: CityMap, max_evals: int | None, overrides: Overrides) -> str:
    """'' if :func:`planner_config` builds from these settings, else its error (an unknown ``--set`` key...)."""
    try:
        planner_config(method, scenario, max_evals, overrides)
    except (ValueError, TypeError) as exc:
        return str(exc)
    return ""


def _set_guard(planner: RhcPlanner | LgvfPlanner, guard_s: float | None) -> None:
    """The wall-clock guard of a planner built before the sim rate was known (RHC only has one)."""
    from gcs_planner.planning.rhc import RhcPlanner

    if isinstance(planner, RhcPlanner):
        planner.config = dataclasses.replace(planner.config, max_time_s=guard_s)


def _build(key: int, method: str, scenario: CityMap, seed: int, max_evals: int | None,
           guard_s: float | None, overrides: Overrides = ()) -> str:
    """The planner of host ``key``: the one :func:`_warm_up` built for these settings, else a new one.

    A planner is built from (method, map, seed, budget) alone (its guard is a setting read at each
    decision), so the pre-built one and one built now are the same planner.
    """
    ready = _READY.pop(key, None)
    if ready is not None and ready[0] == (method, scenario.source, seed, max_evals, overrides):
        planner = ready[1]
        _set_guard(planner, guard_s)
        how = "built during the warm-up"
    else:
        planner = _make(method, scenario, seed, max_evals, guard_s, overrides)
        how = "built now"
    _PLANNERS[key] = planner
    guard = f"{guard_s:.3f} s" if guard_s is not None else "off (lockstep: evaluations only)"
    budget = getattr(getattr(planner, "config", None), "max_evals", None)
    tuned = "".join(f", {k}={v}" for k, v in overrides)
    return f"max_evals {budget}, solve guard {guard}{tuned}, {how}"


def _set_weights(key: int, weights: Mapping[str, float]) -> dict[str, float]:
    """Change the cost weights of the hosted planner (w1 obs, w2 anti-collision, w3 smoothness)."""
    from gcs_planner.planning.cost import CostConfig
    from gcs_planner.planning.lgvf import LgvfPlanner
    from gcs_planner.planning.rhc import RhcPlanner

    def weighted(c: CostConfig) -> CostConfig:
        return dataclasses.replace(c, w_obs=float(weights.get("w1", c.w_obs)), w_ac=float(weights.get("w2", c.w_ac)),
                                   w_reg=float(weights.get("w3", c.w_reg)))

    planner = _PLANNERS[key]
    if isinstance(planner, RhcPlanner):
        planner.config = dataclasses.replace(planner.config, cost=weighted(planner.config.cost))
        cost = planner.config.cost
    elif isinstance(planner, LgvfPlanner):  # its cost only reports the J terms of its plan
        planner.cost_config = weighted(planner.cost_config)
        cost = planner.cost_config
    else:
        raise ValueError("this planner has no cost weights")
    return {"w1": cost.w_obs, "w2": cost.w_ac, "w3": cost.w_reg}


def _cue(key: int, x_m: float, y_m: float, radius_m: float, t_s: float) -> str:
    """An operator's cue to the hosted planner's search (:meth:`Searcher.cue`); what it did with it."""
    searcher = getattr(_PLANNERS[key], "searcher", None)
    if searcher is None:
        return "ignored (this planner has no search)"
    return str(searcher.cue(x_m, y_m, radius_m, t_s))


def _plain(value: Any) -> Any:
    """Builtins/numpy only, so unpickling a Decision in the ground station imports nothing.

    Otherwise the first ``info`` holding, say, an optimizer enum makes the event loop's process
    import the whole optimizer stack, numba included, in the middle of a run (a stall of the
    links; docs/results/design-notes.md).
    """
    if isinstance(value, (str, int, float, bool, type(None), np.ndarray, np.generic)):
        return value
    if isinstance(value, enum.Enum):
        return _plain(value.value)
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return repr(value)


def _decide(key: int, t_s: float, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> tuple[Decision, float]:
    t0, c0 = time.perf_counter(), time.thread_time()
    d = _PLANNERS[key].decide(t_s, uavs, fixes)
    solve = time.perf_counter() - t0
    info = _plain(d.info)
    if isinstance(info, dict):  # the solve's CPU time: the rest of its wall time was waiting for a core
        info["solve_cpu_s"] = time.thread_time() - c0
    return dataclasses.replace(d, info=info), solve


def _warm_up(method: str, scenario: CityMap, max_evals: int | None, key: int | None = None,
             seed: int | None = None, overrides: Overrides = ()) -> float:
    """Load every compiled kernel and cache a decision uses, so nothing compiles in flight.

    With ``key`` and ``seed``, the run's planner is built now too (:func:`_build` takes it) and its
    map tables computed (the search's view table, :meth:`Searcher.prepare`); then a copy of it
    flies the throwaway decisions: two of the search (no fix yet: the belief, the goals, the
    separation guard), one tracking decision on a fix (the cost kernel and the optimizer) and
    one more without a new fix. The run's planner itself decides nothing here (its generator
    and estimator are untouched). Without them (a host that was not told the seed) a throwaway
    planner does the same.
    """
    t0 = time.perf_counter()
    marks = {"worker_process_start": process_start_mono(), "warm_up_start": time.monotonic()}
    import gcs_planner.planning.rhc  # noqa: F401 - numba and the compiled kernels' caches

    marks["worker_imports"] = time.monotonic()
    planner = _make(method, scenario, 0 if seed is None else seed, max_evals, None, overrides)
    searcher = getattr(planner, "searcher", None)
    if searcher is not None:
        searcher.prepare()
    marks["planner_built"] = time.monotonic()
    if key is not None and seed is not None:
        _READY[key] = ((method, scenario.source, seed, max_evals, overrides), planner)
        planner = copy.deepcopy(planner)
    from gcs_planner.planning.rhc import RhcPlanner

    if isinstance(planner, RhcPlanner):
        planner.config = dataclasses.replace(planner.config, max_evals=min(200, max_evals or 200))
    cx, cy = scenario.area.center
    v = scenario.vehicle
    Ts = scenario.timing.sample_time_s
    uavs = [UavObs(i + 1, cx + 60.0 * i, cy, v.altitude_m, 0.0, 0.0, v.airspeed_mps,
                   math.radians(v.roll_limit_deg), scenario.sensor.tan_fov) for i in range(2)]
    planner.decide(0.0, uavs, [])
    planner.decide(Ts, uavs, [])
    planner.decide(2 * Ts, uavs, [TargetFix(1, 2 * Ts, np.array([cx, cy]), None, 5.0)])
    planner.decide(3 * Ts, uavs, [])
    marks["warm_up_end"] = time.monotonic()
    _WARM_MARKS.update(marks)
    _WARM_CPU["warm_up_end"] = time.process_time()
    return time.perf_counter() - t0


def _preload() -> float:
    """Import the planner's modules (numba, the compiled kernels' caches, the estimator's scipy); ``monotonic()`` after."""
    import gcs_planner.planning.methods
    import gcs_planner.planning.rhc  # noqa: F401

    _WARM_MARKS.setdefault("worker_preloaded", time.monotonic())
    return time.monotonic()


def _warm_marks() -> tuple[dict[str, float], dict[str, float]]:
    """The warm-up's ``time.monotonic()`` marks in this worker (one clock for every process on Linux), its CPU."""
    return dict(_WARM_MARKS), dict(_WARM_CPU)


def process_start_mono() -> float:
    """``time.monotonic()`` of this process's start (Linux: its start time in ``/proc``; else now)."""
    now = time.monotonic()
    try:
        with open("/proc/self/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return now
    return now - age if 0.0 <= age < 3600.0 else now


#: Wall seconds between the worker's checks that the ground station still runs.
PARENT_POLL_S = 0.5


def _exit_with_parent(parent_pid: int) -> None:
    """Worker thread: end the worker process once the ground station is gone.

    A ground station that was SIGKILLed cannot shut its worker down, and a pool worker blocked
    on its call queue does not notice: it would live on as an orphan. ``PR_SET_PDEATHSIG``
    does not fit (it fires when the *thread* that started the worker ends, and the pool starts
    workers from whichever thread submits); the parent's pid changing does.
    """
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def _worker_init(parent_pid: int) -> None:
    """Worker process: ignore SIGINT; exit when the ground station ``parent_pid`` is gone.

    Ctrl-C reaches the whole process group; the ground station shuts the worker down itself,
    so no KeyboardInterrupt traceback comes from it.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(parent_pid,), name="parent-watch", daemon=True).start()


class PlannerWorker:
    """Owns the planner executor (``kind``: ``"process"`` or ``"thread"``)."""

    def __init__(self, kind: str = "process") -> None:
        if kind not in ("process", "thread"):
            raise ValueError(f"planner executor must be 'process' or 'thread', got {kind!r}")
        self.kind = kind
        self._key = id(self)
        self._executor: Executor
        if kind == "process":
            self._executor = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                                 initializer=_worker_init, initargs=(os.getpid(),))
        else:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="planner")
        self.built = False
        self.warmed: float | None = None
        self._warming: Future[float] | None = None
        self._preloading: Future[float] | None = None
        #: the warm-up's steps (``time.monotonic()``), read once it is done
        self.warm_marks: dict[str, float] = {}
        #: the worker's CPU seconds at the warm-up's end (``warm_up_end``; a thread worker: the whole process's)
        self.warm_cpu_s: dict[str, float] = {}

    async def _call(self, fn: Callable[..., _T], *args: object) -> _T:
        return await asyncio.get_running_loop().run_in_executor(self._executor, fn, *args)

    def preload(self) -> None:
        """Start the worker and its imports now (before the map is even loaded); returns at once."""
        if self._preloading is None:
            self._preloading = self._executor.submit(_preload)

    def check_config(self, method: str, scenario: CityMap, max_evals: int | None, overrides: Overrides,
                     timeout_s: float = 300.0) -> str:
        """Blocking: '' if the planner's config builds in the worker from these settings, else the error."""
        return str(self._executor.submit(_check, method, scenario, max_evals, overrides).result(timeout_s))

    def start_warm_up(self, method: str, scenario: CityMap, seed: int, max_evals: int | None,
                      overrides: Overrides = ()) -> None:
        """Start the worker and its warm-up now, without waiting (:meth:`warm_up` waits for it).

        The warm-up also builds the run's planner for ``seed`` (the first decision then only
        sets its solve guard), so it runs while the links are brought up.
        """
        if self._warming is None and self.warmed is None:
            self._warming = self._executor.submit(_warm_up, method, scenario, max_evals, self._key, seed, overrides)

    async def warm_up(self, method: str, scenario: CityMap, max_evals: int | None, overrides: Overrides = ()) -> float:
        """Wait for the warm-up :meth:`start_warm_up` started (or run one now); its time in seconds."""
        if self.warmed is not None:
            return self.warmed
        if self._warming is not None:
            warmed: float = await asyncio.wrap_future(self._warming)
            self.warmed = warmed
        else:
            self.warmed = float(await self._call(_warm_up, method, scenario, max_evals, None, None, overrides))
        self.warm_marks, self.warm_cpu_s = await self._call(_warm_marks)
        return self.warmed

    def warm_up_blocking(self, method: str, scenario: CityMap, max_evals: int | None,
                         timeout_s: float = 300.0, overrides: Overrides = ()) -> float:
        """Start the worker and load the planner's compiled code now (before any link opens)."""
        fut = self._warming or self._executor.submit(_warm_up, method, scenario, max_evals, None, None, overrides)
        self.warmed = float(fut.result(timeout_s))
        return self.warmed

    async def build(self, method: str, scenario: CityMap, seed: int, max_evals: int | None,
                    guard_s: float | None, overrides: Overrides = ()) -> str:
        """Build the planner in the worker (seeded from ``seed``, wall-clock guard ``guard_s``, ``--set`` overrides)."""
        info = await self._call(_build, self._key, method, scenario, seed, max_evals, guard_s, overrides)
        self.built = True
        return str(info)

    async def decide(self, t_s: float, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> tuple[Decision, float]:
        """(decision, solve seconds measured inside the worker)."""
        d, solve = await self._call(_decide, self._key, t_s, list(uavs), list(fixes))
        return d, float(solve)

    async def set_weights(self, weights: Mapping[str, float]) -> dict[str, float]:
        """Change the planner's cost weights (``w1``/``w2``/``w3``); the weights now in use."""
        return dict(await self._call(_set_weights, self._key, dict(weights)))

    async def cue(self, x_m: float, y_m: float, radius_m: float, t_s: float) -> str:
        """An operator's cue to the planner's search (map frame, m; sim time ``t_s``); what it did."""
        return str(await self._call(_cue, self._key, x_m, y_m, radius_m, t_s))

    def shutdown(self) -> None:
        """Stop the worker and wait for it, so the process exits cleanly (no leaked semaphores, no orphan).

        A decision under way finishes first (at most the solve guard).
        """
        self._executor.shutdown(wait=True, cancel_futures=True)
