"""tsmsim: an event-camera simulator with exact ground-truth optical flow.

Scenes (textured planes and sprites under known motion) are rendered at any
time, turned into events by an ESIM-like pixel model, and paired with exact
ground-truth flow from the motion model. The estimation half lives in the
separate :mod:`estimator` package.
"""

from tsmsim.events import Events

__version__ = "0.1.0"

__all__ = ["Events", "GroundTruth", "__version__"]


def __getattr__(name: str):
    # GroundTruth on first use: tsmsim.groundtruth brings the renderer and its numba kernels, which a
    # plain `import tsmsim` (the pytest plugin's, for one) does not need.
    if name == "GroundTruth":
        from tsmsim.groundtruth import GroundTruth

        return GroundTruth
    raise AttributeError(f"module 'tsmsim' has no attribute {name!r}")
