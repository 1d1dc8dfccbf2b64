"""Target tracking: the estimator of the target from the camera fixes, and its forecasts."""
