"""Who a simulated vehicle sends to: the peers it heard from, and the ``--out`` addresses (pure).

A vehicle's peers are an ordered map address -> wall time (monotonic s) of its last valid
frame, least recent first, at most :data:`MAX_PEERS` (the least recent is forgotten for a new
one). ``--peer-timeout`` forgets the silent ones (:func:`prune`).
"""

from __future__ import annotations

import socket
from collections import OrderedDict

__all__ = ["MAX_PEERS", "Peers", "destinations", "note_peer", "numeric_host", "prune"]

MAX_PEERS = 16
Peers = OrderedDict[tuple[str, int], float]


def numeric_host(host: str) -> str:
    """The numeric address of ``host`` (as given if it does not resolve)."""
    try:
        return socket.gethostbyname(host)
    except OSError:
        return host


def note_peer(peers: Peers, addr: tuple[str, int], now_wall_s: float) -> bool:
    """Register a frame from ``addr`` at ``now_wall_s``; True when it is a new peer."""
    new = addr not in peers
    if not new:
        peers.move_to_end(addr)
    elif len(peers) >= MAX_PEERS:
        peers.popitem(last=False)
    peers[addr] = now_wall_s
    return new


def prune(peers: Peers, cutoff_wall_s: float) -> None:
    """Forget the peers last heard before ``cutoff_wall_s``."""
    while peers and next(iter(peers.values())) < cutoff_wall_s:
        peers.popitem(last=False)


def destinations(peers: Peers, outs: list[tuple[str, int]]) -> list[tuple[str, int]]:
    """Every peer, then every ``--out`` address that is not one of them."""
    return [*peers, *(o for o in outs if o not in peers)]
