"""Hypothesis profiles of this project's tests: ``tsmsim-ci`` by default (fast, derandomised).

Select another with ``TSMSIM_HYPOTHESIS_PROFILE=thorough`` (or ``--tsmsim-profile=thorough``);
see :mod:`tsmsim.testing.profiles`.
"""

import os

from tsmsim.testing.profiles import PROFILE_ENV, load_profile

load_profile(os.environ.get(PROFILE_ENV, "ci"))
