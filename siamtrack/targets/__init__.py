"""Training targets: pure functions of box geometry (no models, no state)."""
