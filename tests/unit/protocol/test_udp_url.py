"""``udp:HOST:PORT`` parsing shared by sim-vehicle --out and gcs-planner --vehicles/--out."""

import pytest

from protocol.udp_url import parse_udp_url


def test_udp_and_udpout_urls() -> None:
    assert parse_udp_url("udp:127.0.0.1:14550") == ("127.0.0.1", 14550)
    assert parse_udp_url("udpout:localhost:14560") == ("localhost", 14560)


def test_bare_host_port_only_when_allowed() -> None:
    assert parse_udp_url("127.0.0.1:14550", bare_ok=True) == ("127.0.0.1", 14550)
    with pytest.raises(ValueError, match="127.0.0.1:14550"):
        parse_udp_url("127.0.0.1:14550")


@pytest.mark.parametrize("bad", ["udp:", "udp:host", "udp:host:abc", "udp:host:0", "udp:host:70000", "tcp:h:1"])
def test_bad_addresses_name_the_text(bad: str) -> None:
    with pytest.raises(ValueError, match="udp:|port out of range"):
        parse_udp_url(bad, bare_ok=bad.startswith("tcp"))
