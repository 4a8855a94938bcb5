"""tsmsim: an event-camera simulator with exact ground-truth optical flow.

Scenes (textured planes and sprites under known motion) are rendered at any
time, turned into events by an ESIM-like pixel model, and paired with exact
ground-truth flow from the motion model. The estimation half lives in the
separate :mod:`estimator` package.
"""

from tsmsim.events import Events
from tsmsim.groundtruth import GroundTruth

__version__ = "0.1.0"

__all__ = ["Events", "GroundTruth", "__version__"]
