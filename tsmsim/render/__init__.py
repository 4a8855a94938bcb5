"""tsmsim.render: renderers, and the :class:`Renderer` protocol they follow."""

from tsmsim.render.base import Renderer
from tsmsim.render.planar import PlanarRenderer

__all__ = ["PlanarRenderer", "Renderer", "make_renderer"]


def make_renderer(scene, supersampling: int = 1) -> Renderer:
    """The renderer of ``scene``: a :class:`PlanarRenderer` for a planar :class:`~tsmsim.scene.Scene`.

    ``supersampling`` is the render samples per pixel along each axis.
    """
    return PlanarRenderer(scene, supersampling)
