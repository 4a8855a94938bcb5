"""Hypothesis profiles of this project's tests: ``tsmsim-ci`` by default (fast, derandomised).

Select another with ``TSMSIM_HYPOTHESIS_PROFILE=thorough`` (or ``--tsmsim-profile=thorough``);
see :mod:`tsmsim.testing.profiles`.
"""

import os

import numba
import pytest

from tsmsim.testing.profiles import PROFILE_ENV, load_profile

load_profile(os.environ.get(PROFILE_ENV, "ci"))


@pytest.fixture(scope="module")
def one_numba_thread():
    """numba on one thread for a module whose frames are tiny: on a busy machine a parallel launch per
    render costs more than the render. Use with ``pytestmark = pytest.mark.usefixtures("one_numba_thread")``."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(threads)
