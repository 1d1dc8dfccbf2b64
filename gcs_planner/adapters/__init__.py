"""Output adapters of the live ground station (thin, one-directional translators).

- :mod:`gcs_planner.adapters.observers`: the observer protocol the ground station feeds, and
  the Rerun / MQTT observers;
- :mod:`gcs_planner.adapters.rerun_log`: planner state -> a Rerun recording / viewer (its entity
  paths in :mod:`~gcs_planner.adapters.rerun_entities`, its geometry in
  :mod:`~gcs_planner.adapters.rerun_geometry`);
- :mod:`gcs_planner.adapters.mqtt_bridge`: planner state -> MQTT JSON topics, commands <- MQTT.

Import the submodule you need; this package imports nothing so each stays optional.
"""
