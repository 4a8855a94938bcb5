"""Laws of the pytest plugin of tsmsim.testing: its fixtures work in a user's suite, its option picks a profile,
and it leaves a suite's own hypothesis settings alone."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest
from hypothesis import given, settings

from tsmsim.testing import plugin, profiles
from tsmsim.testing.strategies import default_scene, simulate_window, windows

pytest_plugins = ["pytester"]

USER_TESTS = '''
import numpy as np
from hypothesis import given
from tsmsim.testing import strategies as tst

def test_fixtures(tsmsim_scene, tsmsim_window, tsmsim_simulated, tsmsim_events):
    assert tsmsim_events is tsmsim_simulated.events and len(tsmsim_events) > 100
    assert tsmsim_simulated.window == tsmsim_window and tsmsim_simulated.scene == tsmsim_scene
    assert np.allclose(tsmsim_simulated.flow[tsmsim_simulated.mask], [1.0, 0.5], atol=1e-5)

def test_check_fixture(tsmsim_check):
    from tsmsim.testing.check import check_estimator
    assert tsmsim_check is check_estimator

@given(window=tst.windows())
def test_strategies(window):
    assert 0 < window.dt < window.tau
'''

PROFILE_TEST = '''
from hypothesis import given, settings

def test_profile():
    assert (settings.get_current_profile_name(), settings().max_examples) == ({name!r}, {examples})
'''

USER_PROFILE = '''
from hypothesis import given, settings
settings.register_profile("mine", max_examples=7)
settings.load_profile("mine")
'''


@pytest.fixture(autouse=True)
def restore_the_hypothesis_profile(monkeypatch):
    """Most inner runs are in this process: give back this suite's profile afterwards."""
    monkeypatch.delenv(profiles.PROFILE_ENV, raising=False)
    current = settings.get_current_profile_name()
    yield
    settings.load_profile(current)


@pytest.fixture(scope="module")
def simulated_once():
    """An in-process run forgets the modules imported since ``pytester`` started, and numba cannot import its
    own twice: simulate the users' scene and run a strategy before that (a module fixture comes first), so
    that what they import stays."""
    importlib.import_module("tsmsim.testing.check")  # the users' check fixture imports it
    simulate_window(default_scene())

    @settings(max_examples=1)
    @given(windows())
    def draw(window):
        pass
    draw()


def test_a_users_suite_runs_the_fixtures_and_strategies(simulated_once, pytester):
    pytester.makepyfile(test_user=USER_TESTS)
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(passed=3)


@pytest.mark.parametrize(("option", "name", "examples"), [
    ("thorough", profiles.THOROUGH_PROFILE, 500), ("tsmsim-ci", profiles.CI_PROFILE, 25),
])
def test_the_option_loads_its_profile_over_the_suites_own(pytester, option, name, examples):
    pytester.makeconftest(USER_PROFILE)
    pytester.makepyfile(test_profile=PROFILE_TEST.format(name=name, examples=examples))
    pytester.runpytest("-p", "no:cacheprovider", f"--tsmsim-profile={option}").assert_outcomes(passed=1)


def test_without_option_or_variable_the_suites_own_profile_stays(pytester):
    pytester.makeconftest(USER_PROFILE)
    pytester.makepyfile(test_profile=PROFILE_TEST.format(name="mine", examples=7))
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(passed=1)


def test_the_variable_loads_its_profile(pytester, monkeypatch):
    monkeypatch.setenv(profiles.PROFILE_ENV, "thorough")
    pytester.makeconftest(USER_PROFILE)
    pytester.makepyfile(test_profile=PROFILE_TEST.format(name=profiles.THOROUGH_PROFILE, examples=500))
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(passed=1)


def test_an_unknown_profile_is_refused_by_the_option(pytester):
    result = pytester.runpytest("-p", "no:cacheprovider", "--tsmsim-profile=slow")
    assert result.ret != 0
    result.stderr.fnmatch_lines(["*--tsmsim-profile*invalid choice*"])


def test_this_suite_runs_under_the_ci_profile_unless_told():
    assert profiles.profile_name("ci") == profiles.CI_PROFILE and profiles.profile_name("mine") == "mine"
    assert plugin.PROFILE_CHOICES == ("ci", "thorough", profiles.CI_PROFILE, profiles.THOROUGH_PROFILE)
    assert plugin._PROFILE_ENV == profiles.PROFILE_ENV
    assert settings.get_profile(profiles.CI_PROFILE).max_examples == 25
    assert settings.get_profile(profiles.CI_PROFILE).derandomize


def test_importing_the_plugin_leaves_the_simulator_and_hypothesis_to_the_fixtures():
    code = ("import sys, tsmsim.testing.plugin; "
            "print(sorted(m for m in ('hypothesis', 'tsmsim.simulate', 'tsmsim.render.planar', 'tsmsim.scene', "
            "'tsmsim.testing.strategies', 'tsmsim.testing.check') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
