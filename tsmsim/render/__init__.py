"""tsmsim.render: renderers, and the :class:`Renderer` protocol they follow."""

from tsmsim.render.base import Renderer
from tsmsim.render.planar import PlanarRenderer

__all__ = ["PlanarRenderer", "Renderer", "make_renderer"]


def make_renderer(scene, supersampling: int = 1) -> Renderer:
    """The renderer of ``scene``: a :class:`PlanarRenderer` for a planar :class:`~tsmsim.scene.Scene`, a
    :class:`~tsmsim.render.mesh.MeshRenderer` for a :class:`~tsmsim.scene.mesh.MeshScene`.

    ``supersampling`` is the render samples per pixel along each axis. The
    mesh renderer (pyrender) is imported only for a mesh scene.
    """
    from tsmsim.scene.mesh import MeshScene

    if isinstance(scene, MeshScene):
        from tsmsim.render.mesh import MeshRenderer

        return MeshRenderer(scene, supersampling)
    return PlanarRenderer(scene, supersampling)
