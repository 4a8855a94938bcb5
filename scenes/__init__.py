"""The scene catalogue: one TOML file per scene, installed as ``tsmsim.catalogue``.

This folder is mapped into the package by ``pyproject.toml``; read it with
:func:`tsmsim.scene.available_scenes` and :func:`tsmsim.scene.catalogue_toml`.
"""
