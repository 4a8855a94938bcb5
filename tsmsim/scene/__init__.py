"""Scenes: cameras, layers, textures, motions, mesh objects, the TOML loader and the catalogue."""

from tsmsim.scene.loader import (
    SceneError,
    available_scenes,
    catalogue_toml,
    load_scene,
    scene_from_dict,
    scene_from_stored,
    texture_manifest,
)
from tsmsim.scene.mesh import MeshObject, MeshScene, MeshShape
from tsmsim.scene.scene import Camera, Layer, Scene

__all__ = [
    "Camera",
    "Layer",
    "MeshObject",
    "MeshScene",
    "MeshShape",
    "Scene",
    "SceneError",
    "available_scenes",
    "catalogue_toml",
    "load_scene",
    "scene_from_dict",
    "scene_from_stored",
    "texture_manifest",
]
