"""What a tsmsim output file says about how it was made: the stored scene.

Event files written by :func:`tsmsim.simulate.simulate_to_file` hold the
scene's TOML text and, in their metadata, where each ``file`` texture came
from (its path as written, its absolute path at simulation time and its
SHA-256). :func:`stored_scene` rebuilds the scene from that, wherever the
command runs from.
"""

from __future__ import annotations

import os
from pathlib import Path

from tsmsim.io import read_metadata, read_scene_toml
from tsmsim.scene import Scene, scene_from_stored

__all__ = ["stored_scene"]


def stored_scene(path: str | os.PathLike) -> Scene | None:
    """The scene stored in the event file ``path``, or None if it holds none.

    ``file`` textures are looked for at their absolute path at simulation
    time, then relative to the event file's folder, then to the current
    folder, and accepted only with the recorded content hash.

    Raises
    ------
    tsmsim.scene.SceneError
        A texture that cannot be found (the message lists the paths tried).
    """
    path = Path(path)
    text = read_scene_toml(path)
    if text is None:
        return None
    textures = read_metadata(path).get("textures")
    return scene_from_stored(text, source=f"{path}:scene", textures=textures, near=path.parent)
