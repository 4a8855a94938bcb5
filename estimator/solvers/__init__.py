"""estimator.solvers."""
