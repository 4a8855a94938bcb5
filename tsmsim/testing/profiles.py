"""Hypothesis profiles for property tests of flow estimators: ``tsmsim-ci`` and ``tsmsim-thorough``.

``tsmsim-ci`` is fast and reproducible (25 examples, derandomised), for every
run of a test suite; ``tsmsim-thorough`` searches harder (500 examples, random),
for a nightly run. Neither has a deadline (a simulated scene takes a variable
fraction of a second) or fails on slow data generation, and both print the
blob that reproduces a failure.

Select one with the environment variable :data:`PROFILE_ENV`
(``TSMSIM_HYPOTHESIS_PROFILE=thorough``) or, with the pytest plugin
(:mod:`tsmsim.testing.plugin`), the option ``--tsmsim-profile=thorough``;
short (``ci``, ``thorough``) and full names are both accepted. Nothing is
loaded unless asked: a suite's own hypothesis settings stay in force.
"""

from __future__ import annotations

from hypothesis import HealthCheck, settings

__all__ = ["CI_PROFILE", "PROFILES", "PROFILE_ENV", "THOROUGH_PROFILE", "load_profile", "profile_name",
           "register_profiles"]

CI_PROFILE = "tsmsim-ci"
"""Fast profile: 25 examples, derandomised."""
THOROUGH_PROFILE = "tsmsim-thorough"
"""Search profile: 500 examples."""
PROFILE_ENV = "TSMSIM_HYPOTHESIS_PROFILE"
"""Environment variable naming the profile to load."""

PROFILES = {
    CI_PROFILE: dict(max_examples=25, derandomize=True),
    THOROUGH_PROFILE: dict(max_examples=500),
}
"""Profile name -> the settings that set it apart; every profile also has ``deadline=None``,
``suppress_health_check=[HealthCheck.too_slow]`` and ``print_blob=True``."""


def register_profiles() -> None:
    """Register :data:`PROFILES` with hypothesis (again is harmless)."""
    for name, options in PROFILES.items():
        settings.register_profile(name, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                                  print_blob=True, **options)


def profile_name(name: str) -> str:
    """The registered name of ``name``: ``"ci"`` -> ``"tsmsim-ci"``, ``"thorough"`` -> ``"tsmsim-thorough"``;
    any other name unchanged (another registered hypothesis profile)."""
    return f"tsmsim-{name}" if f"tsmsim-{name}" in PROFILES else name


def load_profile(name: str) -> str:
    """Register the profiles and load ``name`` (short or full, see :func:`profile_name`); return its full name.

    Raises
    ------
    hypothesis.errors.InvalidArgument
        No profile of that name is registered.
    """
    register_profiles()
    full = profile_name(name)
    settings.load_profile(full)
    return full
