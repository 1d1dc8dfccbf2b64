"""The golden MAVLink frames (``tests/fixtures/mavlink/frames.json``) for the golden tests.

:func:`frame` gives one frame (its bytes, header and field values); :func:`message_fields`
reads a decoded message's fields in the same form, so ``assert_identical(f.fields,
message_fields(msg))`` checks a decode exactly; :func:`encode_as` encodes a message the way
the frame was made (its sequence number, its signing time) with a fresh cotrack codec, which
is how a builder test compares cotrack's bytes with the golden ones; :func:`receiver` is the
parser a rejected frame is fed to. How the file is made: ``tests/fixtures/mavlink/README.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from typing import Any

from protocol.mavlink_codec import MavlinkCodec, mavlink, signing_key, signing_timestamp
from tests.helpers.paths import REPO

__all__ = ["FIXTURE", "GoldenFrame", "Rejected", "document", "encode_as", "frame", "frames", "message_fields",
           "receiver", "rejected", "signing"]

FIXTURE = REPO / "tests" / "fixtures" / "mavlink" / "frames.json"


@dataclass(frozen=True)
class GoldenFrame:
    """One golden frame: the bytes and what they say."""

    name: str
    message: str
    msgid: int
    src: tuple[int, int]
    seq: int
    link_id: int | None  # signing link id; None: unsigned
    timestamp: int | None  # signing timestamp (10 us units since 2015)
    fields: dict[str, Any]
    data: bytes
    built_by: str
    parsed_by: str

    @property
    def signed(self) -> bool:
        """True for a signed frame (13 signature bytes at the end)."""
        return self.link_id is not None

    @property
    def target_system(self) -> int | None:
        """The system the frame is addressed to (``target_system`` / ``target``), if any."""
        value = self.fields.get("target_system", self.fields.get("target"))
        return None if value is None else int(value)


@dataclass(frozen=True)
class Rejected:
    """A frame a receiver must drop, and the counters it must count it in."""

    name: str
    derived_from: str
    how: str
    receiver: str
    counters: dict[str, int]
    accepted: int
    data: bytes


@cache
def document() -> dict[str, Any]:
    """The fixture file, parsed."""
    return json.loads(FIXTURE.read_text(encoding="utf-8"))


def _value(v: Any, ftype: str) -> Any:
    if isinstance(v, list):
        return [_value(x, ftype) for x in v]
    if ftype in ("float", "double"):
        return float(v)  # "nan" / "inf" / "-inf" as listed for non-finite values
    return v


@cache
def frames() -> dict[str, GoldenFrame]:
    """Every golden frame by name, field values converted as pymavlink decodes them."""
    out = {}
    for e in document()["frames"]:
        cls = getattr(mavlink, f"MAVLink_{e['message'].lower()}_message")
        types = dict(zip(cls.fieldnames, cls.fieldtypes))
        signed = e["signed"] or {}
        out[e["name"]] = GoldenFrame(
            e["name"], e["message"], e["msgid"], (e["src_system"], e["src_component"]), e["seq"],
            signed.get("link_id"), signed.get("timestamp"),
            {k: _value(v, types[k]) for k, v in e["fields"].items()}, bytes.fromhex(e["hex"]),
            e["built_by"], e["parsed_by"])
    return out


def frame(name: str) -> GoldenFrame:
    """The golden frame called ``name``."""
    return frames()[name]


def rejected() -> list[Rejected]:
    """Every frame that must be rejected."""
    return [Rejected(e["name"], e["from"], e["how"], e["receiver"], dict(e["counters"]), e["accepted"],
                     bytes.fromhex(e["hex"])) for e in document()["rejected"]]


def signing() -> tuple[bytes, float]:
    """(signing key, the wall time the signed frames were stamped at), through cotrack's signing_key."""
    s = document()["signing"]
    return signing_key(s["passphrase"]), float(s["now_unix_s"])


def message_fields(msg: Any) -> dict[str, Any]:
    """A decoded pymavlink message's fields, in the dialect's order (char fields as str)."""
    return {name: getattr(msg, name) for name in msg.get_fieldnames()}


def encode_as(codec: MavlinkCodec, msg: Any, gf: GoldenFrame) -> bytes:
    """``msg`` encoded by a fresh ``codec`` as frame ``gf`` was: at its sequence number and signing time.

    The codec first encodes ``gf.seq`` throwaway frames without a wall time (its sequence
    number counts them; a signed codec's timestamp counts 1, 2, ... and then jumps to the
    golden wall time's, far ahead). A signed frame stamped later than that (a second frame of
    one send) must be made by the code that sends it.
    """
    if codec.frames_out != 0:
        raise ValueError("encode_as needs a fresh codec (its sequence number must start at 0)")
    now = None
    if gf.signed:
        _, now = signing()
        if gf.timestamp != signing_timestamp(now):
            raise ValueError(f"{gf.name} is stamped {gf.timestamp}, not at the golden time: send it for real")
    filler = mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3)
    for _ in range(gf.seq):
        codec.encode(filler)
    return codec.encode(msg, now)


def receiver(name: str) -> MavlinkCodec:
    """The parser a rejected frame is fed to (``receivers`` in the fixture file)."""
    key, _ = signing()
    return {
        "gcs": lambda: MavlinkCodec(255, 190),
        "vehicle": lambda: MavlinkCodec(1, 1, own_system_id=1),
        "vehicle_signed": lambda: MavlinkCodec(1, 1, own_system_id=1, key=key),
        "vehicle_2_signed": lambda: MavlinkCodec(2, 1, own_system_id=2, key=key),
    }[name]()

