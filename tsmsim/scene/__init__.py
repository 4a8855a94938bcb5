"""Scenes: cameras, layers, textures, motions and the TOML loader."""

from tsmsim.scene.loader import SceneError, available_scenes, load_scene, scene_from_dict
from tsmsim.scene.scene import Camera, Layer, Scene

__all__ = ["Camera", "Layer", "Scene", "SceneError", "available_scenes", "load_scene", "scene_from_dict"]
