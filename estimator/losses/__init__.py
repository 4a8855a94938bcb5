"""estimator.losses."""
