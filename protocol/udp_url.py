"""``udp:HOST:PORT`` addresses as the command lines write them (sans-IO parsing only)."""

from __future__ import annotations

__all__ = ["parse_udp_url"]


def parse_udp_url(url: str, *, bare_ok: bool = False) -> tuple[str, int]:
    """``udp:HOST:PORT`` (also ``udpout:``; plain ``HOST:PORT`` with ``bare_ok``) -> (host, port).

    Raises:
        ValueError: for anything else, naming the text.
    """
    scheme, sep, rest = url.partition(":")
    if scheme not in ("udp", "udpout"):
        if not bare_ok:
            raise ValueError(f"expected an address like udp:127.0.0.1:14560, got {url!r}")
        rest = url
    host, sep, port = rest.rpartition(":")
    if not sep or not host or ":" in host or not port.isdigit():
        raise ValueError(f"expected an address like udp:127.0.0.1:14560, got {url!r}")
    p = int(port)
    if not 0 < p < 65536:
        raise ValueError(f"port out of range in {url!r}")
    return host, p
