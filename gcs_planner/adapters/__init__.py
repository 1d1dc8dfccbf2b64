"""Output adapters of the live ground station (thin, one-directional translators).

- :mod:`gcs_planner.adapters.rerun_log`: planner state -> a Rerun recording / viewer.
- :mod:`gcs_planner.adapters.mqtt_bridge`: planner state -> MQTT JSON topics, commands <- MQTT.

Import the submodule you need; this package imports nothing so each stays optional.
"""
