"""The ArduPlane-like vehicle logic: modes, parameters, commands, missions, telemetry, FTP."""
