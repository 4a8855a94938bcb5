"""tsmsim.render: renderers, and the :class:`Renderer` protocol they follow."""

from tsmsim.render.base import Renderer
from tsmsim.render.planar import PlanarRenderer

__all__ = ["PlanarRenderer", "Renderer"]
