"""``udp:HOST:PORT`` addresses as the command lines write them (sans-IO parsing only).

The UDP-only form of :mod:`protocol.endpoints` (which holds the one ``HOST:PORT`` grammar), for
the options that can only send UDP first (``sim-vehicle --out``, ``gcs-planner --vehicles``
and ``--out``).
"""

from __future__ import annotations

from protocol.endpoints import parse_endpoint

__all__ = ["parse_udp_url"]


def parse_udp_url(url: str, *, bare_ok: bool = False) -> tuple[str, int]:
    """``udp:HOST:PORT`` (also ``udpout:``; plain ``HOST:PORT`` with ``bare_ok``) -> (host, port).

    Raises:
        ValueError: for anything else, naming the text (a bare address as ``udp:HOST:PORT``).
    """
    udp = url.partition(":")[0] in ("udp", "udpout")
    if not udp and not bare_ok:
        raise ValueError(f"expected an address like udp:127.0.0.1:14560, got {url!r}")
    endpoint = parse_endpoint(url if udp else f"udp:{url}")
    return endpoint.host, endpoint.port
