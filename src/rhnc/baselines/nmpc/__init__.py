"""baselines/nmpc."""
