"""Where the ground station's Rerun recording puts things: entity paths and the default blueprint.

The logger (:class:`gcs_planner.adapters.rerun_log.RerunLogger`) writes these paths; the
simulator writes the truth paths of :mod:`protocol.rerun_layout` into the same recording.

Entity paths (ENU metres, z up; ``<id>`` is the MAVLink system id):

==========================================  ======================  ============================================
path                                        archetype               content
==========================================  ======================  ============================================
``/world``                                  ViewCoordinates         RIGHT_HAND_Z_UP (static)
``/world/buildings``                        Boxes3D                 buildings (static)
``/world/area``                             LineStrips3D            area outline (static)
``/world/uav/<id>/pose``                    Transform3D             position + attitude (ENU, body FLU)
``/world/uav/<id>/pose/airframe``           Boxes3D                 fuselage + wing, inherits the pose (static)
``/world/uav/<id>/trail``                   LineStrips3D            recent reported positions
``/world/uav/<id>/footprint``               LineStrips3D            camera footprint circle r = h tan(fov)
``/world/uav/<id>/los``                     LineStrips3D            UAV -> target estimate; green visible,
                                                                    red occluded, grey outside the footprint
``/world/uav/<id>/plan``                    LineStrips3D            predicted path over the horizon
``/world/uav/<id>/roll_model/<name>``       Scalars                 the identified roll model, per decision:
                                                                    ``lag_s``, ``delay_s``, ``tau_s``,
                                                                    ``turn_gain``, ``rms_deg``, ``sep_margin_m``
``/world/target/estimate``                  Points3D                filtered target position
``/world/target/covariance``                Ellipsoids3D            2-sigma position covariance (flat in z)
``/world/target/prediction``                LineStrips3D            predicted target path over the horizon
``/world/target/fixes/<sysid>``             Points3D                camera geolocation fixes, one entity per UAV
``/world/target/truth``, ``truth_trail``    Points3D, LineStrips3D  truth (simulator side)
``/world/truth/uav/<id>``                   Points3D                true UAV positions (simulator side)
``/metrics/cost``                           Scalars                 cost of the chosen plan
``/metrics/decision_time_s``                Scalars                 wall time of each decision
``/metrics/nfev``                           Scalars                 cost evaluations per decision
``/metrics/visibility/detected``            Scalars                 1 if fixes arrived since the last decision
``/metrics/visibility/truth``               Scalars                 1 if some UAV sees the truth (sim side)
``/metrics/separation/<a>-<b>``             Scalars                 reported distance between UAVs a < b, m
                                                                    (fleets of <= 10 UAVs)
``/metrics/separation/min``                 Scalars                 smallest reported distance, m
``/metrics/separation/limit``               Scalars                 the safety distance (min_separation_m)
``/metrics/separation/truth_min``           Scalars                 smallest true distance (sim side)
``/metrics/roll_cmd/<id>``                  Scalars                 commanded roll, degrees
``/metrics/roll/<id>``                      Scalars                 reported roll, degrees
``/metrics/link/<id>/loss``                 Scalars                 the link's loss fraction from MAVLink
                                                                    sequence gaps (per decision)
``/metrics/<name>``                         Scalars                 anything given to ``log_metrics``
``/events/planner``, ``/events/sim``        TextLog                 events
==========================================  ======================  ============================================

:func:`default_blueprint` lays them out: the 3D view on the left; cost, visibility,
separation, roll commands, decision time and the event log on the right; the time panel on
``sim_time``. The simulator's own entities are in :mod:`protocol.rerun_layout`.
"""

from __future__ import annotations

from typing import Any

from protocol.rerun_layout import EVENTS, SIM_TIME

__all__ = ["DECISION", "M_COST", "M_DETECTED", "M_DT", "M_NFEV", "M_ROLL", "M_ROLL_CMD", "M_SEP", "M_WIND",
           "ROLL_MODEL", "ROLL_MODEL_SCALARS", "SEARCH", "TARGET_COV", "TARGET_EST", "TARGET_FIXES", "TARGET_HYP", "TARGET_PRED", "UAV",
           "default_blueprint"]

#: The decision timeline (sequence 0, 1, ...) of the rows written at each decision.
DECISION = "decision"
UAV = "/world/uav"
TARGET_EST = "/world/target/estimate"
TARGET_COV = "/world/target/covariance"
TARGET_PRED = "/world/target/prediction"
TARGET_HYP = "/world/target/hypotheses"
TARGET_FIXES = "/world/target/fixes"
#: The search (gcs_planner.planning.search.searcher): the belief's richest cells and each UAV's goal; cleared on a fix.
SEARCH = "/world/search"
M_COST = "/metrics/cost"
M_DT = "/metrics/decision_time_s"
M_NFEV = "/metrics/nfev"
M_DETECTED = "/metrics/visibility/detected"
M_SEP = "/metrics/separation"
M_ROLL_CMD = "/metrics/roll_cmd"
M_ROLL = "/metrics/roll"
#: The ground station's filtered wind estimate per UAV (speed, m/s).
M_WIND = "/metrics/wind_speed"
#: Child of ``/world/uav/<id>`` holding the identified roll model's scalars (gcs_planner.fleet.roll_tracker).
ROLL_MODEL = "roll_model"
#: The ``roll_model`` entries logged as scalars.
ROLL_MODEL_SCALARS = ("lag_s", "delay_s", "tau_s", "turn_gain", "rms_deg", "sep_margin_m")


def default_blueprint() -> Any:
    """3D view left; plots and the event log right; time panel on ``sim_time``."""
    import rerun.blueprint as rrb

    plots = rrb.Vertical(
        rrb.TimeSeriesView(origin=M_COST, name="cost"),
        rrb.TimeSeriesView(origin="/metrics/visibility", name="visibility"),
        rrb.TimeSeriesView(origin=M_SEP, name="inter-UAV distance (m)"),
        rrb.TimeSeriesView(origin=M_ROLL_CMD, name="roll commands (deg)"),
        rrb.TimeSeriesView(origin=M_DT, name="decision time (s)"),
        rrb.TextLogView(origin=EVENTS, name="events"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial3DView(origin="/world", name="scene"), plots, column_shares=[3, 2]),
        rrb.TimePanel(timeline=SIM_TIME),
        collapse_panels=False,
    )
