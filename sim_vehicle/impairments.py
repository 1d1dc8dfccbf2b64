"""The simulated radio links: seeded impairments (``--link``) and outages (``--link-outage``).

Everything that happens to a frame between a simulated vehicle and its peers, in sim time and
pure (no sockets, no wall clock): the command-line grammar of both options, one impaired
channel per direction, and the fleet's set of channels and outages that
:class:`sim_vehicle.fleet.SimFleet` feeds.

**Impairments** (``--link SYSIDS:key=value,...``): each option is one :class:`LinkSpec`.
The last spec naming a vehicle decides its link (later specs override earlier ones for the
vehicles they name; a clean spec such as ``2:loss=0`` restores a perfect link). Every
impaired vehicle gets two :class:`ImpairedChannel` objects with the same settings, one per
direction (vehicle -> ground and ground -> vehicle). Model of one channel, per frame
submitted at sim time ``t``:

1. **Loss.** ``burst <= 1``: the frame is lost with probability ``loss`` (independent).
   ``burst > 1``: a two-state Gilbert-Elliott chain (every frame in the Bad state is lost, none in
   the Good state) with mean Bad-run length ``burst`` frames and stationary loss rate ``loss``:
   P(Bad -> Good) = 1 / burst, P(Good -> Bad) = loss / (burst (1 - loss)).
2. **Delay.** A kept frame is delivered at ``t + delay + U(0, jitter)``; jitter alone can reorder.
3. **Reorder.** With probability ``reorder`` the frame is held back by a further
   :data:`REORDER_HOLD_S`, so frames sent after it arrive first.
4. **Duplicate.** With probability ``dup`` a second copy is delivered
   :data:`DUPLICATE_GAP_S` after the first.

Every frame consumes the same five uniform draws whatever happens to it, so changing one
probability does not shift the random stream of the others. Two generators per vehicle are
spawned from the world's ``link`` stream in system-id order (vehicle i: child 2i for
vehicle -> ground, 2i+1 for ground -> vehicle), for every vehicle whether impaired or not,
so one vehicle's fates do not depend on the others' settings and ``--seed`` fixes the fate
of every frame at any speed-up. Each vehicle's camera component (``sim_vehicle.payload``)
sends through a third channel with the vehicle's settings, seeded by child 2N + i of a second
spawn, so the camera's frames never shift the autopilot's fates.

Fates are drawn per frame in submission order, so a lockstep run is repeatable under
impairments only when the ground station sends the same frames at the same hold points: a
retry timed by the wall clock (e.g. a command re-sent after a wall-clock timeout while its
first copy waits in a delayed uplink of a held clock) shifts every later fate of that link.
That is why, in lockstep, the links are clean until the world's first tick (the bring-up
hold at t = 0, :meth:`sim_vehicle.fleet.SimFleet._bringup_hold`): the ground station's bring-up,
with its wall-clock retries, happens then, and every frame after it is sent at a hold point.

**Outages** (``--link-outage SYSID:T_START:T_END``): vehicle SYSID neither sends nor
receives during sim time [T_START, T_END); frames that come due from its channels meanwhile
are lost.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np

__all__ = [
    "DUPLICATE_GAP_S",
    "REORDER_HOLD_S",
    "FleetLinks",
    "ImpairedChannel",
    "LinkImpairment",
    "LinkOutage",
    "LinkSpec",
    "LinkSpecError",
    "check_link_specs",
    "impairment_for",
    "parse_link_outage",
    "parse_link_spec",
]

#: Extra hold of a reordered frame, seconds of sim time.
REORDER_HOLD_S = 0.1
#: Gap between a frame and its duplicate, seconds of sim time.
DUPLICATE_GAP_S = 0.002

P = TypeVar("P")

_KEYS = ("loss", "delay", "jitter", "dup", "reorder", "burst")


class LinkSpecError(ValueError):
    """A ``--link`` or ``--link-outage`` value that cannot be used; the message says which part and why."""


# ---------------------------------------------------------------- the --link grammar


@dataclass(frozen=True)
class LinkImpairment:
    """What one link does to frames (both directions get the same settings).

    Attributes:
        loss: probability that a frame is lost, in [0, 1).
        delay_s: one-way delay, seconds of sim time, in [0, 60].
        jitter_s: extra delay drawn from U(0, jitter_s), seconds, in [0, 60].
        dup: probability that a frame is delivered twice.
        reorder: probability that a frame is held back :data:`REORDER_HOLD_S`.
        burst: mean loss-burst length in frames (>= 1; 1: independent losses).
    """

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    burst: float = 1.0

    def __post_init__(self) -> None:
        for name in ("loss", "dup", "reorder"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise LinkSpecError(f"{name} must be a probability in [0, 1], got {v!r}")
        if self.loss >= 1.0:
            raise LinkSpecError("loss must be < 1 (a link that drops everything is --link-outage)")
        for name in ("delay_s", "jitter_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 60.0):
                raise LinkSpecError(f"{name[:-2]} must be in [0, 60] seconds, got {v!r}")
        if not (math.isfinite(self.burst) and self.burst >= 1.0):
            raise LinkSpecError(f"burst (mean loss-burst length, frames) must be >= 1, got {self.burst!r}")
        if self.burst > 1.0 and self.loss > 0.0 and self.p_good_bad > 1.0:
            raise LinkSpecError(
                f"loss {self.loss:g} with burst {self.burst:g} is impossible for a Gilbert-Elliott "
                f"channel (needs loss <= burst / (burst + 1) = {self.burst / (self.burst + 1):.3f})")

    @property
    def p_good_bad(self) -> float:
        """P(Good -> Bad) of the Gilbert-Elliott chain (burst > 1)."""
        return self.loss / (self.burst * (1.0 - self.loss))

    @property
    def is_clean(self) -> bool:
        """True when the link does nothing to frames (a perfect link; ``burst`` alone does not count)."""
        return (self.loss == 0.0 and self.delay_s == 0.0 and self.jitter_s == 0.0
                and self.dup == 0.0 and self.reorder == 0.0)


@dataclass(frozen=True)
class LinkSpec:
    """One ``--link`` option: which vehicles (None: all) and what their links do."""

    sysids: frozenset[int] | None
    impairment: LinkImpairment = field(default_factory=LinkImpairment)

    def applies_to(self, sysid: int) -> bool:
        """True when this spec names vehicle ``sysid`` (directly or as ``all``)."""
        return self.sysids is None or sysid in self.sysids


def parse_link_spec(text: str) -> LinkSpec:
    """Parse one ``--link`` value, ``SYSIDS:key=value,...``.

    SYSIDS is ``all`` or a comma list of system ids; the keys are loss, delay, jitter, dup,
    reorder and burst (see :class:`LinkImpairment`).

    >>> parse_link_spec("all:loss=0.1,delay=0.1").impairment.loss
    0.1

    Raises:
        LinkSpecError: naming the option and the part that cannot be used.
    """
    head, sep, body = text.partition(":")
    if not sep or not body:
        raise LinkSpecError(f"--link {text!r}: expected SYSIDS:key=value,... (e.g. all:loss=0.1,delay=0.1)")
    # SYSIDS itself may hold commas ("1,3:loss=0.2"): split the body into key=value pairs.
    if head.strip().lower() == "all":
        sysids = None
    else:
        try:
            ids = [int(x) for x in head.split(",") if x.strip()]
        except ValueError:
            raise LinkSpecError(f"--link {text!r}: SYSIDS must be 'all' or a comma list of integers") from None
        if not ids or any(not 1 <= i <= 255 for i in ids):
            raise LinkSpecError(f"--link {text!r}: system ids must be in 1..255")
        sysids = frozenset(ids)
    values: dict[str, float] = {}
    for part in body.split(","):
        key, eq, val = part.partition("=")
        key = key.strip().lower()
        if not eq or key not in _KEYS:
            raise LinkSpecError(f"--link {text!r}: unknown setting {part!r} (use {', '.join(_KEYS)})")
        if key in values:
            raise LinkSpecError(f"--link {text!r}: {key} given twice")
        try:
            values[key] = float(val)
        except ValueError:
            raise LinkSpecError(f"--link {text!r}: {key} needs a number, got {val!r}") from None
    imp = LinkImpairment(loss=values.get("loss", 0.0), delay_s=values.get("delay", 0.0),
                         jitter_s=values.get("jitter", 0.0), dup=values.get("dup", 0.0),
                         reorder=values.get("reorder", 0.0), burst=values.get("burst", 1.0))
    return LinkSpec(sysids, imp)


def impairment_for(specs: tuple[LinkSpec, ...], sysid: int) -> LinkImpairment | None:
    """The impairment of vehicle ``sysid``: the last spec naming it decides (None: a perfect link)."""
    imp = None
    for spec in specs:
        if spec.applies_to(sysid):
            imp = spec.impairment
    return None if imp is None or imp.is_clean else imp


def check_link_specs(specs: tuple[LinkSpec, ...], count: int) -> None:
    """Check that every spec names only vehicles of a fleet of ``count``.

    Raises:
        LinkSpecError: a spec names a vehicle the fleet does not have.
    """
    for spec in specs:
        extra = sorted(s for s in (spec.sysids or ()) if s > count)
        if extra:
            raise LinkSpecError(f"--link: there is no vehicle {extra[0]} (the fleet has {count})")


# ---------------------------------------------------------------- the --link-outage grammar


@dataclass(frozen=True)
class LinkOutage:
    """Vehicle ``sysid`` neither sends nor receives during sim time [start_s, end_s)."""

    sysid: int
    start_s: float
    end_s: float


def parse_link_outage(text: str) -> LinkOutage:
    """Parse one ``--link-outage`` value, ``SYSID:T_START:T_END`` (seconds of sim time).

    Raises:
        LinkSpecError: not three fields, not numbers, SYSID < 1 or T_END <= T_START.
    """
    parts = text.split(":")
    try:
        sysid, t0, t1 = int(parts[0]), float(parts[1]), float(parts[2])
    except (IndexError, ValueError):
        raise LinkSpecError(f"expected SYSID:T_START:T_END, got {text!r}") from None
    if len(parts) != 3 or t1 <= t0 or sysid < 1:
        raise LinkSpecError(f"expected SYSID:T_START:T_END with T_END > T_START, got {text!r}")
    return LinkOutage(sysid, t0, t1)


# ---------------------------------------------------------------- one channel


class ImpairedChannel(Generic[P]):
    """One direction of one link: frames go in with :meth:`submit`, come out with :meth:`due`.

    A frame is any payload (encoded bytes, or a parsed message): the channel only schedules it.

    Args:
        impairment: what the link does.
        rng: this channel's own generator.
    """

    def __init__(self, impairment: LinkImpairment, rng: np.random.Generator) -> None:
        self.impairment = impairment
        self._rng = rng
        self._bad = False
        self._queue: list[tuple[float, int, P]] = []
        self._order = 0
        self.submitted = 0
        self.dropped = 0
        self.duplicated = 0
        self.delayed = 0
        self.delivered = 0

    def submit(self, t_s: float, frame: P) -> None:
        """Offer a frame sent at sim time ``t_s``."""
        imp = self.impairment
        self.submitted += 1
        u_loss, u_jit, u_reo, u_dup, u_state = self._rng.random(5)
        if imp.burst > 1.0:
            # Gilbert-Elliott: move the chain, then the state decides the frame's fate.
            if self._bad:
                self._bad = u_state >= 1.0 / imp.burst
            else:
                self._bad = u_state < imp.p_good_bad
            lost = self._bad
        else:
            lost = u_loss < imp.loss
        if lost:
            self.dropped += 1
            return
        at = t_s + imp.delay_s + imp.jitter_s * u_jit
        if u_reo < imp.reorder:
            at += REORDER_HOLD_S
        if at > t_s:
            self.delayed += 1
        self._push(at, frame)
        if u_dup < imp.dup:
            self.duplicated += 1
            self._push(at + DUPLICATE_GAP_S, frame)

    def _push(self, at: float, frame: P) -> None:
        heapq.heappush(self._queue, (at, self._order, frame))
        self._order += 1

    def due(self, t_s: float) -> list[P]:
        """Frames whose delivery time is <= ``t_s``, in delivery order (ties: submission order)."""
        out = []
        while self._queue and self._queue[0][0] <= t_s + 1e-12:
            out.append(heapq.heappop(self._queue)[2])
        self.delivered += len(out)
        return out

    @property
    def pending(self) -> int:
        """Frames submitted and neither lost nor delivered yet."""
        return len(self._queue)

    def next_due_s(self) -> float | None:
        """Sim time of the next delivery, None when nothing waits."""
        return self._queue[0][0] if self._queue else None


# ---------------------------------------------------------------- the fleet's links


class FleetLinks:
    """The radio links of a fleet: impaired channels ``down[i]`` / ``up[i]`` and the outages.

    ``down[i]`` (vehicle -> peers) and ``up[i]`` (peers -> vehicle) are None for a perfect
    link; ``camera_down[i]`` carries the frames of vehicle ``i``'s camera component with the
    same settings and a generator of its own (spawned after every vehicle's two), so the
    autopilot's frames meet the same fates whether the camera speaks or not; ``gimbal_down[i]``
    likewise its gimbal device's (component 154), spawned after the cameras'. Vehicle ``i``
    (0-based) is system id ``i + 1``.

    Args:
        specs: the ``--link`` specs in command-line order.
        outages: the ``--link-outage`` windows.
        count: vehicles in the fleet.
        link_rng: the world's ``link`` stream (:func:`uavworld.seeding.world_streams`).
    """

    def __init__(self, specs: tuple[LinkSpec, ...], outages: tuple[LinkOutage, ...], count: int,
                 link_rng: np.random.Generator) -> None:
        gens = link_rng.spawn(2 * count)
        camera_gens = link_rng.spawn(count)  # after the vehicles' children: their fates stay as they were
        gimbal_gens = link_rng.spawn(count)  # after the cameras': theirs stay as they were too
        self.outages = outages
        self.down: list[ImpairedChannel[bytes] | None] = [None] * count
        self.up: list[ImpairedChannel[Any] | None] = [None] * count
        self.camera_down: list[ImpairedChannel[bytes] | None] = [None] * count
        self.gimbal_down: list[ImpairedChannel[bytes] | None] = [None] * count
        for i in range(count):
            imp = impairment_for(specs, i + 1)
            if imp is not None:
                self.down[i] = ImpairedChannel(imp, gens[2 * i])
                self.up[i] = ImpairedChannel(imp, gens[2 * i + 1])
                self.camera_down[i] = ImpairedChannel(imp, camera_gens[i])
                self.gimbal_down[i] = ImpairedChannel(imp, gimbal_gens[i])

    @property
    def any(self) -> bool:
        """True when at least one vehicle's link is impaired."""
        return any(ch is not None for ch in self.down)

    def silent(self, index: int, t_s: float) -> bool:
        """True when vehicle ``index`` is in a link outage at sim time ``t_s``."""
        if not self.outages:
            return False
        sysid = index + 1
        return any(o.sysid == sysid and o.start_s <= t_s < o.end_s for o in self.outages)

    def counters(self, index: int) -> dict[str, int]:
        """The impairment counters of vehicle ``index`` (a perfect link counts 0).

        ``link_dropped``, ``link_duplicated``, ``link_delayed`` of the autopilot's two
        directions, and ``camera_link_dropped``, ... of the camera's frames.
        """
        chans = [ch for ch in (self.down[index], self.up[index]) if ch is not None]
        cam = self.camera_down[index]
        return {"link_dropped": sum(c.dropped for c in chans),
                "link_duplicated": sum(c.duplicated for c in chans),
                "link_delayed": sum(c.delayed for c in chans),
                "camera_link_dropped": 0 if cam is None else cam.dropped,
                "camera_link_duplicated": 0 if cam is None else cam.duplicated,
                "camera_link_delayed": 0 if cam is None else cam.delayed}
