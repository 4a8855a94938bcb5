"""Hypothesis profiles and test profiles of this project's tests.

``tsmsim-ci`` by default (fast, derandomised); select another with
``TSMSIM_HYPOTHESIS_PROFILE=thorough`` (or ``--tsmsim-profile=thorough``), see
:mod:`tsmsim.testing.profiles`.

The thorough profile also runs the tests marked ``@pytest.mark.thorough``: end-to-end runs
that take many seconds each (whole sweeps, killed workers, real recordings through every
format). The CI profile deselects them, so that ``make test`` stays within its budget;
``make test-slow`` (``pytest -m thorough``) runs just them, on the CI hypothesis profile, and
``make test-thorough`` runs everything.
"""

import os

import numba
import pytest

from tsmsim.testing.profiles import PROFILE_ENV, load_profile, profile_name

load_profile(os.environ.get(PROFILE_ENV, "ci"))


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "thorough: a slow end-to-end test, run only under TSMSIM_HYPOTHESIS_PROFILE=thorough (make test-thorough)",
    )


def _thorough(config) -> bool:
    """The thorough profile, chosen by ``--tsmsim-profile`` or else by the environment."""
    chosen = config.getoption("--tsmsim-profile", default=None) or os.environ.get(PROFILE_ENV, "ci")
    return profile_name(chosen) == profile_name("thorough")


def pytest_collection_modifyitems(config, items):
    if _thorough(config) or "thorough" in (config.getoption("markexpr") or ""):
        return  # the thorough profile, or a run that selects by the marker itself (`-m thorough`)
    slow = [item for item in items if item.get_closest_marker("thorough")]
    if slow:
        config.hook.pytest_deselected(items=slow)
        items[:] = [item for item in items if not item.get_closest_marker("thorough")]


@pytest.fixture(scope="module")
def one_numba_thread():
    """numba on one thread for a module whose frames are tiny: on a busy machine a parallel launch per
    render costs more than the render. Use with ``pytestmark = pytest.mark.usefixtures("one_numba_thread")``."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(threads)
