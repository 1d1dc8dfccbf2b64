"""protocol.endpoints: the one parser of tcp:/udpin:/udp: addresses."""

from __future__ import annotations

import pytest

from protocol.endpoints import Endpoint, EndpointKind, parse_endpoint


@pytest.mark.parametrize(("text", "kind", "host", "port"), [
    ("tcp:127.0.0.1:5762", EndpointKind.TCP, "127.0.0.1", 5762),
    ("udpin:0.0.0.0:14550", EndpointKind.UDPIN, "0.0.0.0", 14550),
    ("udp:localhost:14560", EndpointKind.UDPOUT, "localhost", 14560),
    ("udpout:127.0.0.1:14560", EndpointKind.UDPOUT, "127.0.0.1", 14560),
    ("TCP:host.example:1", EndpointKind.TCP, "host.example", 1),
])
def test_parses_the_three_kinds(text, kind, host, port) -> None:
    assert parse_endpoint(text) == Endpoint(kind, host, port)


def test_canonical_url_writes_udpout_as_udp() -> None:
    assert parse_endpoint("udpout:127.0.0.1:14560").url == "udp:127.0.0.1:14560"
    assert str(parse_endpoint("tcp:127.0.0.1:5762")) == "tcp:127.0.0.1:5762"


@pytest.mark.parametrize("text", ["127.0.0.1:5762", "serial:/dev/ttyUSB0:57600", "tcp:127.0.0.1",
                                  "tcp::5762", "tcp:127.0.0.1:abc", "tcp:::1:5762", "udp:127.0.0.1:0",
                                  "udpin:127.0.0.1:65536", ""])
def test_rejects_anything_else_naming_the_text(text) -> None:
    with pytest.raises(ValueError, match="127.0.0.1|range"):
        parse_endpoint(text)
