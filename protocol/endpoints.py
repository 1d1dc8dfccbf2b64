"""MAVLink endpoint addresses as the command lines write them: ``tcp:``, ``udpin:``, ``udp:`` (sans-IO).

One parser for every program that connects to an autopilot (``sim-vehicle --autopilot``, the
ground station's vehicle addresses):

- ``tcp:HOST:PORT``: a TCP client of a server at HOST:PORT (ArduPilot SITL's serial ports,
  5760 + 10 N and up); the client reconnects when the server closes the connection.
- ``udpin:HOST:PORT``: bind HOST:PORT and wait; the peer sends first (ArduPilot's
  ``udpclient:`` serial option, MAVProxy's ``--out``), and is answered at the address it
  sent from.
- ``udp:HOST:PORT`` (also ``udpout:``): send to HOST:PORT first (a UDP server that answers
  whoever wrote to it, such as cotrack's simulated vehicles).

HOST is a name or an IPv4 address (IPv6 literals are not accepted: the port separator would be
ambiguous); PORT is 1..65535. Parsing only: nothing here opens a socket.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["Endpoint", "EndpointKind", "parse_endpoint"]

_EXAMPLE = "tcp:127.0.0.1:5762, udpin:0.0.0.0:14550 or udp:127.0.0.1:14560"


class EndpointKind(enum.Enum):
    """How a link reaches its peer (see the module docstring)."""

    TCP = "tcp"
    UDPIN = "udpin"
    UDPOUT = "udp"


_SCHEMES = {"tcp": EndpointKind.TCP, "udpin": EndpointKind.UDPIN, "udp": EndpointKind.UDPOUT,
            "udpout": EndpointKind.UDPOUT}


@dataclass(frozen=True)
class Endpoint:
    """A parsed endpoint address.

    Attributes:
        kind: TCP client, UDP bound (peer sends first) or UDP sending first.
        host: host name or IPv4 address (for ``udpin`` the local address to bind).
        port: TCP or UDP port, 1..65535.
    """

    kind: EndpointKind
    host: str
    port: int

    @property
    def url(self) -> str:
        """The canonical text form, e.g. ``tcp:127.0.0.1:5762`` (``udpout:`` is written ``udp:``)."""
        return f"{self.kind.value}:{self.host}:{self.port}"

    def __str__(self) -> str:
        return self.url


def parse_endpoint(text: str) -> Endpoint:
    """``tcp:HOST:PORT``, ``udpin:HOST:PORT`` or ``udp:HOST:PORT`` (``udpout:`` too) -> :class:`Endpoint`.

    Raises:
        ValueError: anything else (no or an unknown scheme, a missing host, a port that is not
            a number in 1..65535), naming the text and giving examples.
    """
    scheme, sep, rest = text.strip().partition(":")
    kind = _SCHEMES.get(scheme.lower()) if sep else None
    if kind is None:
        raise ValueError(f"expected an address like {_EXAMPLE}, got {text!r}")
    host, sep, port = rest.rpartition(":")
    if not sep or not host or ":" in host or not port.isdigit():
        raise ValueError(f"expected an address like {_EXAMPLE}, got {text!r}")
    number = int(port)
    if not 0 < number < 65536:
        raise ValueError(f"port out of range (1..65535) in {text!r}")
    return Endpoint(kind, host, number)
