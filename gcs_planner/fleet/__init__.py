"""What the ground station knows of each vehicle: tracks, clocks, prediction, wind, obstacles."""
