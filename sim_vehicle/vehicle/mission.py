"""MAVLink mission protocol for one vehicle (pure): upload, download, clear, set current.

Stores one item list per mission type (0 mission, 1 fence, 2 rally). Items are kept in
MISSION_ITEM_INT form (global frames: x/y in degE7; local frames: metres * 1e4) and served as
MISSION_ITEM_INT, or as legacy MISSION_ITEM when the ground station asks with the legacy
MISSION_REQUEST. Uploads: MISSION_COUNT -> we send MISSION_REQUEST_INT(seq) for each item
(re-requested every ``retry_s`` sim seconds, ``max_retries`` times) -> MISSION_ACK.
As in ArduPilot, item 0 of the mission is the home position and is never flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from protocol.mavlink_codec import mavlink as ml

__all__ = ["MissionItem", "MissionProtocol", "GLOBAL_FRAMES", "LOCAL_FRAMES"]

MAX_ITEMS = 500
GLOBAL_FRAMES = frozenset({ml.MAV_FRAME_GLOBAL, ml.MAV_FRAME_GLOBAL_RELATIVE_ALT, ml.MAV_FRAME_GLOBAL_INT,
                           ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, ml.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                           ml.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
LOCAL_FRAMES = frozenset({ml.MAV_FRAME_LOCAL_NED, ml.MAV_FRAME_LOCAL_ENU, ml.MAV_FRAME_LOCAL_OFFSET_NED,
                          ml.MAV_FRAME_BODY_NED, ml.MAV_FRAME_BODY_OFFSET_NED})
MAV_MISSION_ACCEPTED = ml.MAV_MISSION_ACCEPTED
MAV_MISSION_ERROR = ml.MAV_MISSION_ERROR
MAV_MISSION_UNSUPPORTED = ml.MAV_MISSION_UNSUPPORTED
MAV_MISSION_NO_SPACE = ml.MAV_MISSION_NO_SPACE
MAV_MISSION_INVALID_SEQUENCE = ml.MAV_MISSION_INVALID_SEQUENCE
MAV_MISSION_OPERATION_CANCELLED = ml.MAV_MISSION_OPERATION_CANCELLED
_TYPE_MISSION = ml.MAV_MISSION_TYPE_MISSION


@dataclass(frozen=True)
class MissionItem:
    """One stored item in MISSION_ITEM_INT units."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


def _item_from_msg(msg: Any) -> MissionItem:
    """MISSION_ITEM_INT or MISSION_ITEM -> MissionItem (legacy float x/y converted)."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1e4
        x = int(round(x * scale)) if math.isfinite(x) else 0
        y = int(round(y * scale)) if math.isfinite(y) else 0
    return MissionItem(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current),
                       int(msg.autocontinue), float(msg.param1), float(msg.param2),
                       float(msg.param3), float(msg.param4), int(x), int(y), float(msg.z))


class _Upload:
    def __init__(self, sysid: int, compid: int, mtype: int, count: int, t_s: float) -> None:
        self.sysid, self.compid, self.mtype, self.count = sysid, compid, mtype, count
        self.items: list[MissionItem] = []
        self.last_request_t = t_s
        self.retries = 0


class MissionProtocol:
    """Mission storage and protocol state machine; methods return messages to send."""

    def __init__(self, retry_s: float = 1.0, max_retries: int = 20) -> None:
        self.items: dict[int, list[MissionItem]] = {
            _TYPE_MISSION: [], ml.MAV_MISSION_TYPE_FENCE: [], ml.MAV_MISSION_TYPE_RALLY: []}
        self.current = 0
        self.retry_s = retry_s
        self.max_retries = max_retries
        self._upload: _Upload | None = None
        self.changed = False  # set when a new mission (type 0) was stored; owner clears it

    @property
    def mission(self) -> list[MissionItem]:
        """The stored mission (type 0) items; item 0 is home."""
        return self.items[_TYPE_MISSION]

    def handle(self, msg: Any, t_s: float) -> list[Any]:
        """Handle one mission-protocol message addressed to us; return replies."""
        kind = msg.get_type()
        src_s, src_c = msg.get_srcSystem(), msg.get_srcComponent()
        mtype = int(getattr(msg, "mission_type", _TYPE_MISSION))
        if kind == "MISSION_REQUEST_LIST":
            if mtype not in self.items:
                return [ml.MAVLink_mission_ack_message(src_s, src_c, MAV_MISSION_UNSUPPORTED, mtype)]
            return [ml.MAVLink_mission_count_message(src_s, src_c, len(self.items[mtype]), mtype)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.items.get(mtype, [])
            if not 0 <= msg.seq < len(items):
                return [ml.MAVLink_mission_ack_message(src_s, src_c, MAV_MISSION_INVALID_SEQUENCE, mtype)]
            return [self._item_msg(items[msg.seq], src_s, src_c, mtype, legacy=kind == "MISSION_REQUEST")]
        if kind == "MISSION_COUNT":
            if mtype not in self.items:
                return [ml.MAVLink_mission_ack_message(src_s, src_c, MAV_MISSION_UNSUPPORTED, mtype)]
            if msg.count > MAX_ITEMS:
                return [ml.MAVLink_mission_ack_message(src_s, src_c, MAV_MISSION_NO_SPACE, mtype)]
            if msg.count == 0:
                self._store(mtype, [])
                return [ml.MAVLink_mission_ack_message(src_s, src_c, MAV_MISSION_ACCEPTED, mtype)]
            self._upload = _Upload(src_s, src_c, mtype, int(msg.count), t_s)
            return [ml.MAVLink_mission_request_int_message(src_s, src_c, 0, mtype)]
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self._upload
            if up is None or up.mtype != mtype:
                if mtype == _TYPE_MISSION and msg.current == 2:  # ArduPilot "guided mode" waypoint
                    return []
                return [ml.MAVLink_mission_ack_message(src_s, src_c, MAV_MISSION_ERROR, mtype)]
            expect = len(up.items)
            if msg.seq != expect:
                if msg.seq < expect:  # duplicate of one we have: ask for the next again
                    return [ml.MAVLink_mission_request_int_message(src_s, src_c, expect, mtype)]
                return [ml.MAVLink_mission_ack_message(src_s, src_c, MAV_MISSION_INVALID_SEQUENCE, mtype)]
            up.items.append(_item_from_msg(msg))
            up.last_request_t = t_s
            up.retries = 0
            if len(up.items) == up.count:
                self._upload = None
                self._store(mtype, up.items)
                return [ml.MAVLink_mission_ack_message(src_s, src_c, MAV_MISSION_ACCEPTED, mtype)]
            return [ml.MAVLink_mission_request_int_message(src_s, src_c, len(up.items), mtype)]
        if kind == "MISSION_CLEAR_ALL":
            if mtype == ml.MAV_MISSION_TYPE_ALL:
                for k in self.items:
                    self._store(k, [])
            elif mtype in self.items:
                self._store(mtype, [])
            return [ml.MAVLink_mission_ack_message(src_s, src_c, MAV_MISSION_ACCEPTED, mtype)]
        if kind == "MISSION_SET_CURRENT":
            if 0 <= msg.seq < len(self.mission):
                self.current = int(msg.seq)
                self.changed = True
            return [self.current_msg()]
        if kind == "MISSION_ACK":
            if self._upload is not None and self._upload.sysid == src_s and msg.type != MAV_MISSION_ACCEPTED:
                self._upload = None  # the ground station cancelled its upload
            return []
        return []

    def poll(self, t_s: float) -> list[Any]:
        """Re-request a missing upload item after ``retry_s``; give up after ``max_retries``."""
        up = self._upload
        if up is None or t_s - up.last_request_t < self.retry_s:
            return []
        up.retries += 1
        up.last_request_t = t_s
        if up.retries > self.max_retries:
            self._upload = None
            return [ml.MAVLink_mission_ack_message(up.sysid, up.compid, MAV_MISSION_OPERATION_CANCELLED, up.mtype)]
        return [ml.MAVLink_mission_request_int_message(up.sysid, up.compid, len(up.items), up.mtype)]

    def current_msg(self) -> Any:
        """MISSION_CURRENT for the current item and the mission's length."""
        return ml.MAVLink_mission_current_message(self.current, len(self.mission))

    def _store(self, mtype: int, items: list[MissionItem]) -> None:
        self.items[mtype] = list(items)
        if mtype == _TYPE_MISSION:
            self.current = 1 if len(items) > 1 else 0
            self.changed = True

    @staticmethod
    def _item_msg(it: MissionItem, tgt_s: int, tgt_c: int, mtype: int, *, legacy: bool) -> Any:
        if legacy:
            scale = 1e-7 if it.frame in GLOBAL_FRAMES else 1e-4
            return ml.MAVLink_mission_item_message(
                tgt_s, tgt_c, it.seq, it.frame, it.command, it.current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x * scale, it.y * scale, it.z, mtype)
        return ml.MAVLink_mission_item_int_message(
            tgt_s, tgt_c, it.seq, it.frame, it.command, it.current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype)
