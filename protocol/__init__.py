"""cotrack protocol layer: MAVLink codec helpers, frames and units, signing (sans-IO)."""
