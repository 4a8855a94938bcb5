"""The pytest plugin of :mod:`tsmsim.testing`: fixtures for testing a flow estimator, and a profile option.

Installed with tsmsim (entry point ``pytest11``), so every test suite of the
environment has, with nothing to import:

- ``tsmsim_scene``: a small scene dict (:func:`tsmsim.testing.strategies.default_scene`:
  the brick photograph translating at (1.0, 0.5) px per dt, 64 x 48 px);
- ``tsmsim_window``: its estimation window, :data:`~tsmsim.testing.strategies.DEFAULT_WINDOW`
  (``t0`` = 60 ms, the paper's tau = 50 ms and dt = 5 ms);
- ``tsmsim_simulated``: that scene simulated over that window with its exact ground truth
  (a :class:`~tsmsim.testing.strategies.SimulatedWindow`: ``events``, ``flow`` px per dt, ``mask``);
- ``tsmsim_events``: its events (:class:`tsmsim.events.Events`);
- ``tsmsim_check``: :func:`tsmsim.testing.check.check_estimator`, so that a suite's test of its
  estimator is two lines::

      def test_my_estimator(tsmsim_check):
          tsmsim_check(my_estimator).raise_on_failure()

and the option ``--tsmsim-profile=ci|thorough``, which loads that hypothesis
profile (:mod:`tsmsim.testing.profiles`); so does the environment variable
``TSMSIM_HYPOTHESIS_PROFILE``. Without either, the suite's own hypothesis
settings are left alone.

pytest imports this module in every run of the environment, so it imports
only the standard library at first; each fixture imports what it needs.
Override a fixture in a ``conftest.py`` to test on another scene or window.
"""

from __future__ import annotations

import os

import pytest

__all__ = [
    "pytest_addoption",
    "pytest_configure",
    "tsmsim_check",
    "tsmsim_events",
    "tsmsim_scene",
    "tsmsim_simulated",
    "tsmsim_window",
]

PROFILE_CHOICES = ("ci", "thorough", "tsmsim-ci", "tsmsim-thorough")
"""Values of ``--tsmsim-profile``; the short names are those of :data:`tsmsim.testing.profiles.PROFILES`."""
_PROFILE_ENV = "TSMSIM_HYPOTHESIS_PROFILE"
""":data:`tsmsim.testing.profiles.PROFILE_ENV`, written out: importing that module imports hypothesis."""


def pytest_addoption(parser: pytest.Parser) -> None:
    """Add ``--tsmsim-profile``."""
    group = parser.getgroup("tsmsim", "tsmsim.testing (event-based optical flow)")
    group.addoption("--tsmsim-profile", choices=PROFILE_CHOICES, default=None,
                    help="load this hypothesis profile of tsmsim.testing: ci (25 examples, derandomised) or "
                         "thorough (500); default: the TSMSIM_HYPOTHESIS_PROFILE variable, else none")


def pytest_configure(config: pytest.Config) -> None:
    """Load the profile the option or the environment names, if any (the option wins)."""
    name = config.getoption("tsmsim_profile") or os.environ.get(_PROFILE_ENV)
    if name:
        from tsmsim.testing.profiles import load_profile

        load_profile(name)


@pytest.fixture
def tsmsim_scene() -> dict:
    """A small scene dict for :func:`tsmsim.scene.scene_from_dict` (a fresh copy per test)."""
    from tsmsim.testing.strategies import default_scene

    return default_scene()


@pytest.fixture
def tsmsim_window():
    """The estimation window :data:`tsmsim.testing.strategies.DEFAULT_WINDOW` (an ``estimator.Window``)."""
    from tsmsim.testing.strategies import DEFAULT_WINDOW

    return DEFAULT_WINDOW


@pytest.fixture
def tsmsim_simulated(tsmsim_scene, tsmsim_window):
    """``tsmsim_scene`` simulated over ``tsmsim_window``, noise-free, with its ground truth."""
    from tsmsim.testing.strategies import simulate_window

    return simulate_window(tsmsim_scene, tsmsim_window)


@pytest.fixture
def tsmsim_events(tsmsim_simulated):
    """The events of ``tsmsim_simulated`` (a :class:`tsmsim.events.Events`)."""
    return tsmsim_simulated.events


@pytest.fixture
def tsmsim_check():
    """:func:`tsmsim.testing.check.check_estimator`: ``tsmsim_check(estimate, **options) -> CheckReport``."""
    from tsmsim.testing.check import check_estimator

    return check_estimator
