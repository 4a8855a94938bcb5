"""Property-based validation of event-based optical-flow estimators against exact ground truth.

Four modules, one concept each:

- :mod:`tsmsim.testing.strategies`: hypothesis strategies for textures, motions,
  scenes, sensor settings, windows and event arrays, and simulated windows with
  their true flow;
- :mod:`tsmsim.testing.analytic`: exact events of sharp patterns in translation
  (crossing times in closed form, no simulator);
- :mod:`tsmsim.testing.check`: :func:`check_estimator`, the property suite run
  against any callable that maps an event window to a flow;
- :mod:`tsmsim.testing.laws`: the laws an ESIM-like simulator obeys, checked on
  plain arrays, for users who write their own simulator;
- :mod:`tsmsim.testing.profiles`: the hypothesis profiles ``tsmsim-ci`` (fast,
  derandomised) and ``tsmsim-thorough``, selected by ``TSMSIM_HYPOTHESIS_PROFILE``.

The pytest plugin (:mod:`tsmsim.testing.plugin`, registered by entry point)
gives any test suite the fixtures ``tsmsim_check``, ``tsmsim_scene``,
``tsmsim_window`` and ``tsmsim_simulated``, and the option ``--tsmsim-profile``.
See ``docs/testing.md``.

The names below load their module on first use, so that importing this
package (as pytest does for the plugin) costs nothing.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "check": (
        "CHECK_CASES", "DEFAULT_BOUNDS", "PROPERTIES", "CheckCase", "CheckReport", "EstimatorCallError",
        "EstimatorCheckError", "PropertyResult", "check_estimator",
    ),
    "laws": (
        "LawResult", "ThresholdCrossings", "check_event_counts", "check_event_stream", "check_flow_integrates",
        "check_refractory_gap", "event_counts", "integrate_flow", "threshold_crossings",
    ),
    "profiles": ("load_profile",),
    "strategies": ("SimulatedWindow", "simulate_window"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

_MODULES = ("analytic", "check", "laws", "plugin", "profiles", "strategies")

__all__ = sorted(_MODULE_OF) + list(_MODULES)


def __getattr__(name: str) -> Any:
    if name in _MODULES:
        return importlib.import_module(f"tsmsim.testing.{name}")
    if name in _MODULE_OF:
        return getattr(importlib.import_module(f"tsmsim.testing.{_MODULE_OF[name]}"), name)
    raise AttributeError(f"module 'tsmsim.testing' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
