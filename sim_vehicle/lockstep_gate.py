"""The simulator's side of the lockstep release: how far the world may run, which ACKs are owed.

The release itself is ``protocol.lockstep``; this module is pure (no sockets, no clock).
Each vehicle's link carries its own released horizon (physics ticks). The world may advance to
the smallest horizon over the vehicles that are *holding*: not silent (``--link-outage`` at the
current sim time) and not passed by the world while they were silent (their old horizon is
stale: it cannot hold the fleet back until the ground station's next release reaches them).
With nobody holding, the largest horizon applies (the ground station keeps releasing the
silent links too, so the fleet does not stop when every link is down).

A release is answered when the world has reached it (ticks >= horizon): ``COMMAND_ACK``
ACCEPTED, ``result_param2`` = the ticks reached, addressed to the sender. A release already
reached (0 at start: the handshake) is answered at once. A repeated release of the same
horizon from the same sender before it is reached is answered once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from protocol.lockstep import LOCKSTEP_COMMAND, Release
from protocol.mavlink_codec import mavlink as ml

__all__ = ["LockstepGate", "PendingAck", "release_ack"]


def release_ack(result: int, ticks: int, target_system: int, target_component: int) -> Any:
    """The COMMAND_ACK answering a release (``result_param2`` = ticks reached, 0 when DENIED)."""
    return ml.MAVLink_command_ack_message(LOCKSTEP_COMMAND, result, 0, int(ticks),
                                          target_system, target_component)


@dataclass(frozen=True, order=True)
class PendingAck:
    """A release not yet reached: horizon and who asked."""

    horizon: int
    target_system: int
    target_component: int


class LockstepGate:
    """Per-vehicle released horizons and the ACKs they are owed.

    Args:
        count: vehicles (fleet indices 0..count-1).
    """

    def __init__(self, count: int) -> None:
        self.horizon = [0] * count
        self._pending: list[list[PendingAck]] = [[] for _ in range(count)]
        self.releases = [0] * count
        self.acks = [0] * count
        self.acks_lost = [0] * count

    def release(self, index: int, rel: Release, src: tuple[int, int], ticks_now: int) -> bool:
        """Record a release from ``src`` (system, component) on vehicle ``index``'s link.

        Returns:
            True when the world has reached it already (the caller ACKs it at once with
            ``ticks_now``); otherwise the ACK is owed and :meth:`reached` hands it out later.
        """
        self.releases[index] += 1
        self.horizon[index] = max(self.horizon[index], rel.ticks)
        if rel.ticks <= ticks_now:
            self.acks[index] += 1
            return True
        p = PendingAck(rel.ticks, src[0], src[1])
        if p not in self._pending[index]:
            self._pending[index].append(p)
            self._pending[index].sort()
        return False

    def target(self, ticks_now: int, silent: list[bool]) -> int:
        """Ticks the world may reach now, given which vehicles are ``silent`` at this sim time.

        The smallest horizon of the holding vehicles, else the largest of all (module
        docstring); a value at or below ``ticks_now`` means held.
        """
        holding = [h for h, s in zip(self.horizon, silent) if not s and h >= ticks_now]
        if holding:
            return min(holding)
        return max(self.horizon) if self.horizon else ticks_now

    def reached(self, index: int, ticks_now: int, silent: bool) -> list[PendingAck]:
        """The pending releases of ``index`` reached at ``ticks_now``, removed from the pending list.

        A silent vehicle sends nothing: its reached releases are dropped (counted in
        ``acks_lost``) and the list returned is empty.
        """
        pend = self._pending[index]
        k = 0
        while k < len(pend) and pend[k].horizon <= ticks_now:
            k += 1
        if not k:
            return []
        done, self._pending[index] = pend[:k], pend[k:]
        if silent:
            self.acks_lost[index] += len(done)
            return []
        self.acks[index] += len(done)
        return done

    def pending(self, index: int) -> int:
        """Releases of vehicle ``index`` not reached yet (ACKs owed)."""
        return len(self._pending[index])
