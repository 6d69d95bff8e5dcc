"""Rendering virtual catadioptric camera: a textured hall, rendered through the mirror model."""

from .hall import HallScene, Pillar, build_scene
from .renderer import CatadioptricRenderer

__all__ = ["HallScene", "Pillar", "build_scene", "CatadioptricRenderer"]
