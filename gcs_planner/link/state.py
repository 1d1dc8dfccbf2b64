"""The link state machine: what the ground station may do with one vehicle, changed by named events.

States (:class:`LinkState`) change only through the named transitions of :data:`TRANSITIONS`
(applied by :meth:`gcs_planner.link.vehicle_link.VehicleLink.transition`):

``CONNECTING --identified--> CONFIGURING --configured--> ENGAGING --engaged--> ACTIVE``;
``ACTIVE --pilot_took_over--> PILOT --handed_back--> ACTIVE`` (another tool switched the
vehicle out of GUIDED: no mode change, no setpoints until it is back in GUIDED);
any identified state ``--lost--> LOST`` (silent for ``silence_s`` of sim time, see
:mod:`gcs_planner.fleet.known_fleet`) ``--heard_again--> CONFIGURING`` (bring-up again, re-GUIDED).

Only ACTIVE vehicles are planned and sent setpoints; PILOT and LOST ones become obstacles
(:mod:`gcs_planner.fleet.obstacles`).
"""

from __future__ import annotations

import enum

__all__ = ["IDENTIFIED", "TRANSITIONS", "LinkState"]


class LinkState(enum.Enum):
    """Where a vehicle link is in its life (the values are what the summary and MQTT show)."""

    CONNECTING = "connecting"
    CONFIGURING = "configuring"
    ENGAGING = "engaging"
    ACTIVE = "active"
    PILOT = "pilot"
    LOST = "lost"


#: The states of a link whose vehicle is identified (its system id known) and not lost.
IDENTIFIED = (LinkState.CONFIGURING, LinkState.ENGAGING, LinkState.ACTIVE, LinkState.PILOT)

#: (event, from-state) -> to-state. Any other (event, state) pair is a programming error.
TRANSITIONS: dict[tuple[str, LinkState], LinkState] = {
    ("identified", LinkState.CONNECTING): LinkState.CONFIGURING,
    ("configured", LinkState.CONFIGURING): LinkState.ENGAGING,
    ("engaged", LinkState.ENGAGING): LinkState.ACTIVE,
    ("pilot_took_over", LinkState.ACTIVE): LinkState.PILOT,
    ("handed_back", LinkState.PILOT): LinkState.ACTIVE,
    ("heard_again", LinkState.LOST): LinkState.CONFIGURING,
    **{("lost", s): LinkState.LOST for s in IDENTIFIED},
}
