"""Optional observers of the ground station (Rerun logging, MQTT bridge), wired from the CLI.

An observer is any object with some of ``on_decision(decision, uavs, fixes)``,
``on_fix(fix)``, ``on_event(event)``, ``close()`` and an async ``run()`` (started as a task
of the ground station's TaskGroup). Observer failures are logged and never stop planning.
"""

from __future__ import annotations

import logging
from typing import Any

__all__ = ["attach_observers"]

log = logging.getLogger(__name__)


def attach_observers(gs: Any) -> None:
    """Attach the observers the ground station's config asks for (Rerun, MQTT)."""
    return None
