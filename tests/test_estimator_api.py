"""The estimator's public API: one window type, times by keyword, one sigma default, a small namespace."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

import numpy as np
import pytest

import estimator
from estimator import DEFAULT_VARIANCE_SIGMA, EventArrays, Window
from estimator.losses import VarianceLoss, loss_options, make_loss, variance_loss
from estimator.metrics import event_mask, flow_warp_loss
from estimator.representation import image_of_warped_events, select_window, time_surfaces
from estimator.solvers import DenseVarianceParams

TIME_NAMES = {"t0", "t_ref", "tau", "dt", "t_start", "t_end", "interval"}
"""Parameter names that hold a time in seconds."""

MODULES = [
    "estimator", "estimator.defaults", "estimator.estimate", "estimator.losses", "estimator.losses.registry",
    "estimator.losses.robust", "estimator.losses.surface_matching", "estimator.losses.variance",
    "estimator.metrics", "estimator.representation", "estimator.solvers", "estimator.solvers.patch",
    "estimator.solvers.dense_surface_matching", "estimator.solvers.dense_variance", "estimator.solvers.tv",
    "estimator.splat", "estimator.denoise", "estimator.units", "estimator.vis", "estimator.window",
]


def _public_callables():
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        for name in module.__all__:
            value = getattr(module, name)
            if inspect.isfunction(value):
                yield f"{module_name}.{name}", value
            elif inspect.isclass(value) and "__init__" in vars(value) and not hasattr(value, "__dataclass_fields__"):
                yield f"{module_name}.{name}", value.__init__


@pytest.mark.parametrize(("name", "function"), list(_public_callables()), ids=lambda v: v if isinstance(v, str) else "")
def test_a_function_with_several_times_takes_them_by_keyword(name, function):
    times = [p for p in inspect.signature(function).parameters.values() if p.name in TIME_NAMES]
    if len(times) > 1:
        assert all(p.kind is p.KEYWORD_ONLY for p in times), f"{name}: {[p.name for p in times]}"


@pytest.mark.parametrize(
    "function", [time_surfaces, select_window, event_mask, image_of_warped_events, variance_loss, VarianceLoss],
    ids=lambda f: f.__name__,
)
def test_the_building_blocks_refuse_positional_times(function):
    events = EventArrays(np.array([1]), np.array([1]), np.array([0.1]), np.ones(1, np.int8))
    leading = (events, (4, 4)) if function in (time_surfaces, select_window, event_mask) else (events, (4, 4), np.zeros(2))
    with pytest.raises(TypeError):
        function(*leading, 0.1, 0.05)


def test_every_variance_entry_point_defaults_to_the_same_sigma():
    defaults = {
        "VarianceLoss": inspect.signature(VarianceLoss).parameters["sigma"].default,
        "variance_loss": inspect.signature(variance_loss).parameters["sigma"].default,
        "image_of_warped_events": inspect.signature(image_of_warped_events).parameters["sigma"].default,
        "flow_warp_loss": inspect.signature(flow_warp_loss).parameters["sigma"].default,
        "make_loss('variance')": loss_options("variance")["sigma"],
        "DenseVarianceParams": DenseVarianceParams().sigma,
    }
    assert defaults == dict.fromkeys(defaults, DEFAULT_VARIANCE_SIGMA)
    assert DEFAULT_VARIANCE_SIGMA == 1.0


def test_the_variance_entry_points_agree_by_default():
    rng = np.random.default_rng(2)
    n = 300
    window = Window(0.1, 0.02, 0.004)
    events = EventArrays(rng.integers(0, 12, n), rng.integers(0, 10, n), rng.uniform(0.07, 0.11, n),
                         np.ones(n, np.int8))
    flow = np.array([0.7, -0.4])
    times = dict(t_ref=window.t0, dt=window.dt, t_start=window.start, t_end=window.end)
    registered = make_loss("variance", events, (10, 12), window)(flow)
    direct = variance_loss(events, (10, 12), flow, **times)
    built = VarianceLoss(events, (10, 12), **times)(flow)
    blurred = image_of_warped_events(events, (10, 12), flow, **times)
    assert registered[0] == direct[0] == built[0] == pytest.approx(-blurred.var(), rel=1e-12)
    np.testing.assert_array_equal(registered[1], direct[1])
    assert direct[0] != variance_loss(events, (10, 12), flow, **times, sigma=0.0)[0]


def test_top_level_exports_the_common_calls():
    expected = {
        "estimate_flow", "FlowEstimate", "Window", "make_loss", "available_losses", "register_loss", "LOSSES",
        "dense_flow", "DENSE_METHODS", "estimate_patch_flow", "loss_landscape", "evaluate_flow", "FlowMetrics",
        "event_mask", "time_surfaces", "image_of_warped_events",
    }
    assert expected <= set(estimator.__all__)


@pytest.mark.parametrize("module_name", MODULES)
def test_all_names_exist_and_none_is_private(module_name):
    module = importlib.import_module(module_name)
    assert sorted(set(module.__all__)) == sorted(module.__all__)
    for name in module.__all__:
        assert hasattr(module, name), name
        assert not name.startswith("_"), name


@pytest.mark.parametrize(
    ("module_name", "kernels"),
    [
        ("estimator.representation", ["vote_kernel", "blur_kernel", "warped_cell", "event_flows"]),
        ("estimator.losses.robust", ["SUM_FASTMATH", "sum_rho_of_difference", "rho_and_derivative"]),
    ],
)
def test_raw_kernels_are_not_public(module_name, kernels):
    module = importlib.import_module(module_name)
    for kernel in kernels:
        assert kernel not in module.__all__
        assert kernel in vars(module) or f"_{kernel}" in vars(module)  # still there for the estimator's own modules


def test_importing_the_estimator_loads_no_tsmsim_module():
    code = (
        "import sys, estimator, estimator.solvers, estimator.losses, estimator.metrics, estimator.vis; "
        "print([m for m in sys.modules if m.split('.')[0] == 'tsmsim'])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip() == "[]"
