"""Scenes: the data (:mod:`~gimpx.scene.scene`, :mod:`~gimpx.scene.settings`), their
validation into a prepared run (:mod:`~gimpx.scene.validate`) and TOML
(:mod:`~gimpx.scene.toml`)."""

from gimpx.scene.scene import Scene
from gimpx.scene.settings import Loading, OutputSettings
from gimpx.scene.toml import EFFECTS, MATERIALS, register_effect, register_material
from gimpx.scene.validate import PreparedScene, prepare

__all__ = [
    "EFFECTS",
    "MATERIALS",
    "Loading",
    "OutputSettings",
    "PreparedScene",
    "Scene",
    "prepare",
    "register_effect",
    "register_material",
]
