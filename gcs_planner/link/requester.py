"""Request / response over one vehicle link: send, wait for the matching answer, retry.

Every step of the bring-up (:mod:`gcs_planner.link.bringup`) and the lockstep handshake
(:mod:`gcs_planner.link.lockstep`) is a request whose answer is a message the vehicle sends
back (COMMAND_ACK, PARAM_VALUE, HEARTBEAT). The link feeds every decoded message to
:meth:`Requester.feed`; a request completes on the first message its predicate accepts.
Timeouts are in wall seconds: they are about the network, not the simulation.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from gcs_planner.link.identity import AUTOPILOT_COMPID, acknowledges
from protocol.mavlink_codec import mavlink

__all__ = ["Requester"]


class Requester:
    """Request / response over a link: send, wait for a matching message, retry.

    Args:
        send: sends one MAVLink message to the vehicle.
        timeout_s: wall seconds to wait for each answer.
        retries: attempts by default.
    """

    def __init__(self, send: Callable[[Any], None], timeout_s: float, retries: int) -> None:
        self._send = send
        self.timeout_s = timeout_s
        self.retries = retries
        self.sysid: int | None = None  # the vehicle's, once identified
        self._waiters: list[tuple[Callable[[Any], bool], asyncio.Future[Any]]] = []
        self.answers = 0  # requests answered, ever (bring-up progress)

    def feed(self, msg: Any) -> None:
        """Every message from the vehicle: completes the requests it answers."""
        for pred, fut in list(self._waiters):
            if not fut.done() and pred(msg):
                fut.set_result(msg)
                self.answers += 1

    async def request(self, send: Callable[[], None], pred: Callable[[Any], bool],
                      retries: int | None = None) -> Any | None:
        """Send, wait for a matching message, retry; None after all retries.

        Args:
            send: sends the request (called once per attempt).
            pred: accepts the answer.
            retries: attempts (None: the requester's default).
        """
        loop = asyncio.get_running_loop()
        for _ in range(self.retries if retries is None else retries):
            fut: asyncio.Future[Any] = loop.create_future()
            entry = (pred, fut)
            self._waiters.append(entry)
            try:
                send()
                return await asyncio.wait_for(fut, self.timeout_s)
            except TimeoutError:
                continue
            finally:
                self._waiters.remove(entry)
        return None

    async def command_ack(self, command: int, *params: float) -> int | None:
        """Send COMMAND_LONG until its COMMAND_ACK arrives; the result, or None."""
        p = list(params) + [0.0] * (7 - len(params))
        msg = mavlink.MAVLink_command_long_message(self.sysid, AUTOPILOT_COMPID, command, 0, *p)
        ack = await self.request(lambda: self._send(msg), lambda m: acknowledges(m, command))
        return None if ack is None else int(ack.result)

    async def read_param(self, name: str, retries: int | None = None) -> float | None:
        """PARAM_REQUEST_READ by name; the value, or None if the vehicle never answered."""
        def pred(m: Any) -> bool:
            return bool(m.get_type() == "PARAM_VALUE" and m.param_id == name)
        msg = mavlink.MAVLink_param_request_read_message(
            self.sysid, AUTOPILOT_COMPID, name.encode("ascii"), -1)
        ans = await self.request(lambda: self._send(msg), pred, retries)
        return None if ans is None else float(ans.param_value)
