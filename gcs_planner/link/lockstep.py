"""Ground-station lockstep: the ground station paces the simulator (``gcs-planner --lockstep``).

The wire protocol is :mod:`protocol.lockstep`: the ground station *releases* the world up to a
tick count (MAV_CMD_USER_1), the simulator runs to it, sends what its vehicles reported on the
way, and acknowledges the tick count it reached (COMMAND_ACK ACCEPTED, ``result_param2``).
Nothing here is timed by the sim clock's wall-clock rate, so a run makes the same decisions at
any speed and under any load. The pieces:

- :class:`LockstepStatus`: the outcome of a link's handshake.
- :class:`LinkLockstep`: one link's side (the link owns it). The **handshake** follows the
  identification of the vehicle (:func:`gcs_planner.link.bringup.bring_up`): a release of the
  horizon already released (0 at start) must be answered ACCEPTED; DENIED (a simulator whose
  clock runs freely), UNSUPPORTED or no answer within ``handshake_timeout_s`` stops the bring-up
  of that link with the one-line error of :meth:`LinkLockstep.refusal` (the run ends, the CLI
  exits 2). After it, every release is a GCS HEARTBEAT then the release
  (:meth:`LinkLockstep.release`), and :meth:`LinkLockstep.wait_acked` waits for its ACK.
- :class:`LockstepPacer`: the paced decision loop. Decision k is at sim time t_k = k Ts
  (N_k = round(t_k * physics_rate_hz) ticks). The pacer waits for the ACKs of N_k from every
  live link (a link whose ACK does not come within ``ack_timeout_s`` wall seconds is skipped
  for that step and counted; a lost link is not waited for), so the ground station has
  everything the vehicles sent up to t_k; the fleet's clocks then read t_k
  (:meth:`gcs_planner.fleet.known_fleet.KnownFleet.pin_time`, so silence is judged in sim time
  and a held clock never looks like silence), and the decision is made for t_k with the solve
  guard off (evaluations only: deterministic). The span to t_{k+1} is then released in
  sub-steps at the setpoint rate (10 Hz of sim time): at each, every ACTIVE vehicle gets the
  plan's roll for that instant and every link a HEARTBEAT and the release of the sub-step's
  end (the last one N_{k+1}). The first decision is at the first t_k where a vehicle is ACTIVE
  and a fix has arrived, or one span later without any (the vehicles loiter on their own
  meanwhile). Before a step, vehicles still being brought up are waited for (while their
  requests keep being answered the clock stays held: the bring-up is at a fixed sim time); a
  bring-up that needs sim time to pass (an impaired uplink delays the requests in sim time)
  stalls for ``bringup_stall_s`` wall and the span is released.
- :class:`HeldSimulatorWatch`: the reverse mismatch, a ground station *without* ``--lockstep``
  facing a simulator held in lockstep (its :data:`~protocol.lockstep.HELD_TEXT` STATUSTEXT and
  no sim progress): the run ends with the hint to run with ``--lockstep``.
"""

from __future__ import annotations

import asyncio
import enum
import logging
import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.link.identity import GCS_HEARTBEAT, acknowledges
from gcs_planner.link.requester import Requester
from gcs_planner.link.state import LinkState
from protocol.lockstep import HELD_TEXT, LOCKSTEP_COMMAND, release_message
from protocol.mavlink_codec import mavlink

__all__ = ["HeldSimulatorWatch", "LinkLockstep", "LockstepPacer", "LockstepStatus", "PacedDecisions",
           "PacedLink", "handshake_outcome"]

log = logging.getLogger(__name__)


class LockstepStatus(enum.Enum):
    """The outcome of a link's lockstep handshake (the values are what the summary shows)."""

    PENDING = "pending"
    ACCEPTED = "accepted"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    NO_ANSWER = "no answer"

    @property
    def refused(self) -> bool:
        """True for an outcome that ends the run (neither accepted nor still pending)."""
        return self not in (LockstepStatus.PENDING, LockstepStatus.ACCEPTED)


def handshake_outcome(ack: Any | None) -> LockstepStatus:
    """The status a handshake ends in, from the release's COMMAND_ACK (None: no answer).

    ACCEPTED is a simulator in lockstep, DENIED one whose clock runs freely; any other result
    is a vehicle that does not speak the release.
    """
    if ack is None:
        return LockstepStatus.NO_ANSWER
    if ack.result == mavlink.MAV_RESULT_ACCEPTED:
        return LockstepStatus.ACCEPTED
    if ack.result == mavlink.MAV_RESULT_DENIED:
        return LockstepStatus.DENIED
    return LockstepStatus.UNSUPPORTED


class LinkLockstep:
    """One vehicle link's side of the lockstep: handshake, releases, acknowledgements.

    Args:
        send: sends one MAVLink message to the vehicle (the link's own ``send``).

    Attributes:
        status: the handshake's outcome.
        acked_ticks: the largest horizon (ticks) the simulator acknowledged on this link.
        released_ticks: the last horizon released on this link.
        ack_timeouts: releases whose ACK did not come in time.
        missed_last_ack: the previous release went unacknowledged (an outage, or gone).
        held_notices: HELD_TEXT STATUSTEXTs seen (a simulator held in lockstep, facing a
            ground station without ``--lockstep``).
    """

    def __init__(self, send: Callable[[Any], None]) -> None:
        self._send = send
        self.status = LockstepStatus.PENDING
        self.acked_ticks = -1
        self.released_ticks = 0
        self.ack_timeouts = 0
        self.missed_last_ack = False
        self.held_notices = 0
        self._acked = asyncio.Event()

    def refusal(self, sysid: int | None, url: str) -> str | None:
        """The one-line error of a refused handshake (None: accepted or pending)."""
        where = f"vehicle {sysid} at {url}"
        if self.status is LockstepStatus.DENIED:
            return (f"{where} is not in lockstep (start sim-vehicle with --lockstep, "
                    "or run gcs-planner without --lockstep)")
        if self.status.refused:
            return (f"{where} does not speak cotrack's lockstep release (MAV_CMD_USER_1): "
                    f"{self.status.value}")
        return None

    def release(self, sysid: int, ticks: int, decision: int) -> None:
        """A GCS HEARTBEAT, then the release of the world up to ``ticks`` (after the span's setpoint)."""
        self._send(GCS_HEARTBEAT)
        self._send(release_message(sysid, ticks, decision))
        self.released_ticks = ticks

    async def handshake(self, requests: Requester, timeout_s: float, sysid: int, url: str) -> LockstepStatus:
        """Release the horizon already released (0 at start) until its COMMAND_ACK; the outcome.

        Args:
            requests: the link's requester (retries every ``requests.timeout_s``).
            timeout_s: wall seconds to wait for the answer in all.
            sysid: the vehicle's system id.
            url: the vehicle's URL (for the error).
        """
        tries = max(1, int(math.ceil(timeout_s / requests.timeout_s)))
        ack = await requests.request(lambda: self.release(sysid, self.released_ticks, 0),
                                     lambda m: acknowledges(m, LOCKSTEP_COMMAND), retries=tries)
        self.status = handshake_outcome(ack)
        if self.status is LockstepStatus.ACCEPTED:
            log.info("uav%s: lockstep handshake accepted (sim at tick %s)", sysid,
                     int(getattr(ack, "result_param2", 0)))
        else:
            log.error("%s", self.refusal(sysid, url))
        return self.status

    def on_ack(self, msg: Any) -> None:
        """A COMMAND_ACK of the release: an ACCEPTED one moves :attr:`acked_ticks` forward."""
        if msg.result == mavlink.MAV_RESULT_ACCEPTED:
            ticks = int(getattr(msg, "result_param2", 0))
            if ticks > self.acked_ticks:
                self.acked_ticks = ticks
                self._acked.set()
                self._acked = asyncio.Event()

    def on_statustext(self, msg: Any, name: str) -> None:
        """A STATUSTEXT (ground station without lockstep): count a held simulator's notice, say it once."""
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
        if text.startswith(HELD_TEXT):
            self.held_notices += 1
            if self.held_notices == 1:
                log.error("%s: %r: the simulator is in lockstep: run gcs-planner with --lockstep",
                          name, text.rstrip("\x00"))

    async def wait_acked(self, ticks: int, timeout_s: float) -> bool:
        """Wait (wall ``timeout_s``) until the simulator acknowledged ``ticks`` on this link."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while self.acked_ticks < ticks:
            left = deadline - loop.time()
            if left <= 0:
                return False
            try:
                await asyncio.wait_for(self._acked.wait(), left)
            except TimeoutError:
                return self.acked_ticks >= ticks
        return True


class PacedLink(Protocol):
    """What the pacer needs of a vehicle link (:class:`gcs_planner.link.vehicle_link.VehicleLink`)."""

    sysid: int | None  # the vehicle's system id, None until identified
    url: str
    state: LinkState
    lockstep: LinkLockstep
    requests: Requester  # its answers count the bring-up's progress

    @property
    def name(self) -> str:
        """``uav<sysid>`` (for the log)."""

    @property
    def plannable(self) -> bool:
        """True when the vehicle is ACTIVE (it gets setpoints)."""

    def current_roll(self) -> float | None:
        """The plan's roll for the current (acknowledged) instant, None: none."""

    def send_setpoint(self, roll_rad: float) -> None:
        """Send one roll setpoint now."""

    def check_silence(self) -> bool:
        """Declare the vehicle lost if it is silent at the fleet's (pinned) sim time."""


class PacedDecisions(Protocol):
    """What the pacer needs of the decision loop (:class:`gcs_planner.decision_loop.DecisionLoop`)."""

    first_decision_t: float | None  # sim time of the first decision, None before it
    end_t: float | None  # sim time the run ends, None before the first decision

    async def decide_at(self, t_s: float) -> bool:
        """Decide for the acknowledged instant ``t_s``; False when no decision was applied."""


class LockstepPacer:
    """The paced decision loop (see the module doc): :meth:`run` returns at the end of the run.

    Args:
        links: the vehicle links.
        fleet: the fleet state (its clocks are pinned to each acknowledged horizon).
        physics_rate_hz: the simulator's physics rate (ticks per sim second).
        sample_time_s: Ts, sim seconds between decisions.
        ack_timeout_s: wall seconds to wait for a link's ACK before going on without it.
        handshake_timeout_s: wall seconds to wait for the stragglers' handshakes once one answered.
        bringup_stall_s: wall seconds without an answer after which a bring-up is taken to need
            sim time and the span is released.
        setpoint_hz: sub-steps per sim second between decisions (the setpoint rate).

    Attributes:
        steps: spans released so far.
        ack_timeouts: ACKs missed so far, over every link.
        error: why the run cannot go on (a refused handshake), None otherwise.
    """

    #: wall seconds a link that missed its last ACK is waited for once the others answered
    STRAGGLER_GRACE_S = 0.2

    def __init__(self, links: Sequence[PacedLink], fleet: KnownFleet, *, physics_rate_hz: float,
                 sample_time_s: float, ack_timeout_s: float = 10.0, handshake_timeout_s: float = 10.0,
                 bringup_stall_s: float = 2.0, setpoint_hz: float = 10.0) -> None:
        self.links = links
        self.fleet = fleet
        self.physics_rate_hz = physics_rate_hz
        self.sample_time_s = sample_time_s
        self.ack_timeout_s = ack_timeout_s
        self.handshake_timeout_s = handshake_timeout_s
        self.bringup_stall_s = bringup_stall_s
        self.setpoint_hz = setpoint_hz
        self.steps = 0
        self.ack_timeouts = 0
        self.error: str | None = None

    def live(self) -> list[PacedLink]:
        """The links to wait for: identified, handshaken and not lost."""
        return [lk for lk in self.links if lk.sysid is not None and lk.lockstep.status is LockstepStatus.ACCEPTED
                and lk.state is not LinkState.LOST]

    async def run(self, decisions: PacedDecisions) -> None:
        """Pace the simulator and decide at every sample instant until the run's end.

        Between decisions the span is released in ``round(Ts * setpoint_hz)`` sub-steps, each
        after the vehicles got the plan's roll for its instant: setpoints at the same sim-time
        rate as the free-running stream (10 Hz by default), so a lossy uplink costs a tenth of
        a span per lost setpoint. Sets :attr:`error` and returns when a vehicle refused the
        handshake.
        """
        Ts, rate = self.sample_time_s, self.physics_rate_hz
        substeps = max(1, int(round(Ts * self.setpoint_hz)))
        if not await self._await_handshakes():
            return
        # A simulator already past t = 0 (a ground station restarted against a held world)
        # answered the handshake with the ticks it reached: start on the first grid point there.
        reached = max((lk.lockstep.acked_ticks for lk in self.live()), default=0)
        k = max(0, math.ceil(reached / (Ts * rate) - 1e-9))
        if k:
            log.warning("lockstep: the simulator is at tick %d already: the first step is t=%.2f s", reached, k * Ts)
        plannable_since: int | None = None
        while True:
            t_k = k * Ts
            n_k = int(round(t_k * rate))
            for lk in self.live():
                if lk.sysid is not None and lk.lockstep.released_ticks < n_k:  # a world already under way
                    lk.lockstep.release(lk.sysid, n_k, k)
            await self._hold_at(n_k)
            await self._await_bringup()
            end = decisions.end_t
            if end is not None and t_k >= end - 1e-9:
                log.info("lockstep: the run ends at t=%.2f s (%d steps)", t_k, k)
                return
            if any(lk.plannable for lk in self.links):
                plannable_since = k if plannable_since is None else plannable_since
            else:
                plannable_since = None
            if decisions.first_decision_t is not None or (
                    plannable_since is not None and (self.fleet.has_fixes or k > plannable_since)):
                await decisions.decide_at(t_k)
            # The span to the next decision in sub-steps at the setpoint rate (as the free-running
            # stream): at each, every vehicle gets the plan's roll for that instant, then the
            # release of the sub-step (a lost setpoint costs one sub-step, not the whole span).
            n_next = int(round((k + 1) * Ts * rate))
            bounds = sorted({int(round((t_k + j * Ts / substeps) * rate)) for j in range(1, substeps)}
                            - {n_k, n_next}) + [n_next]
            for n_rel in bounds:
                for lk in self.links:
                    if lk.plannable:
                        roll = lk.current_roll()
                        if roll is not None:
                            lk.send_setpoint(roll)
                for lk in self.links:
                    if lk.sysid is not None and lk.lockstep.status is LockstepStatus.ACCEPTED:
                        lk.lockstep.release(lk.sysid, n_rel, k + 1 if n_rel == n_next else k)
                if n_rel != n_next:
                    await self._hold_at(n_rel)
            self.steps += 1
            k += 1

    async def _hold_at(self, ticks: int) -> None:
        """Wait for the ACKs of ``ticks``, pin the fleet's clocks there, then watch for silence."""
        await self._await_acks(ticks)
        self.fleet.pin_time(ticks / self.physics_rate_hz)
        for lk in self.links:
            lk.check_silence()

    async def _await_handshakes(self) -> bool:
        """Wait until every link is identified and handshaken.

        At most ``handshake_timeout_s`` wall for the stragglers once one answered; False (and
        :attr:`error`) on a refusal.
        """
        loop = asyncio.get_running_loop()
        deadline: float | None = None
        while True:
            for lk in self.links:
                why = lk.lockstep.refusal(lk.sysid, lk.url)
                if why is not None:
                    self.error = why
                    return False
            done = [lk for lk in self.links if lk.lockstep.status is LockstepStatus.ACCEPTED]
            if len(done) == len(self.links):
                return True
            if done:
                deadline = deadline or loop.time() + self.handshake_timeout_s
                if loop.time() > deadline:
                    log.warning("lockstep: going on without %s (no handshake within %.0f s)",
                                [lk.url for lk in self.links if lk.lockstep.status is not LockstepStatus.ACCEPTED],
                                self.handshake_timeout_s)
                    return True
            await asyncio.sleep(0.01)

    async def _await_acks(self, ticks: int) -> None:
        """Wait for the ACKs of ``ticks``.

        ``ack_timeout_s`` for a link that answered last time; a link that missed its previous
        ACK (silent: in an outage, or gone) only until the others have answered plus
        :attr:`STRAGGLER_GRACE_S`, so an outage costs the run one timeout, not one per
        sub-step, until the vehicle is declared lost.
        """
        timeout_s = self.ack_timeout_s
        live = self.live()
        fresh = [lk for lk in live if not lk.lockstep.missed_last_ack]
        stale = [lk for lk in live if lk.lockstep.missed_last_ack]
        oks = dict(zip(fresh, await asyncio.gather(*(lk.lockstep.wait_acked(ticks, timeout_s) for lk in fresh)),
                       strict=True))
        if stale:
            grace = self.STRAGGLER_GRACE_S if fresh else timeout_s
            oks.update(zip(stale, await asyncio.gather(*(lk.lockstep.wait_acked(ticks, grace) for lk in stale)),
                           strict=True))
        for lk, ok in oks.items():
            ls = lk.lockstep
            ls.missed_last_ack = not ok
            if not ok:
                ls.ack_timeouts += 1
                self.ack_timeouts += 1
                if ls.ack_timeouts <= 3 or ls.ack_timeouts % 50 == 0:
                    log.warning("lockstep: %s did not acknowledge tick %d (%d missed so far): skipped",
                                lk.name, ticks, ls.ack_timeouts)

    async def _await_bringup(self) -> None:
        """Hold the clock while identified vehicles are being brought up and answering."""
        def pending() -> list[PacedLink]:
            return [lk for lk in self.live() if lk.state is not LinkState.ACTIVE and lk.state is not LinkState.PILOT]
        loop = asyncio.get_running_loop()
        answers = -1
        last_progress = loop.time()
        while pending():
            now_answers = sum(lk.requests.answers for lk in pending())
            if now_answers != answers:
                answers, last_progress = now_answers, loop.time()
            elif loop.time() - last_progress > self.bringup_stall_s:
                return  # its requests wait for sim time: release the span
            await asyncio.sleep(0.005)


class HeldSimulatorWatch:
    """Tells when a lockstep simulator holds its clock for a ground station without ``--lockstep``.

    Args:
        links: the vehicle links (their :attr:`LinkLockstep.held_notices`).
        fleet: the fleet state (the sim time its vehicles reported).
        wall_s: the wall time the watch starts from.
    """

    def __init__(self, links: Sequence[PacedLink], fleet: KnownFleet, wall_s: float) -> None:
        self.links = links
        self.fleet = fleet
        self._progress_wall = wall_s  # last wall time the vehicles' sim time advanced
        self._progress_sim = -math.inf

    def held(self, wall_s: float, patience_s: float) -> bool:
        """True when a held notice came and the sim time has not advanced for ``patience_s`` wall."""
        sim = max((tr.rx_sim_s for tr in self.fleet.tracks.values() if tr.rx_sim_s is not None),
                  default=-math.inf)
        if sim > self._progress_sim:
            self._progress_sim, self._progress_wall = sim, wall_s
        held = any(lk.lockstep.held_notices for lk in self.links)
        return held and wall_s - self._progress_wall > patience_s
