"""cotrack ground station: target estimation, RHC planning (CRO and baselines), MAVLink links."""
