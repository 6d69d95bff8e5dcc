"""Scene points for the ideal-feature simulation: a rectangular hall with features on its walls."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class HallSpec:
    """A hall centred on the world origin.

    half_x, half_y: half extents, metres (walls at x = +/-half_x, y = +/-half_y).
    points_per_wall: features per wall. z_min, z_max: feature heights above the floor, metres.
    seed: the feature layout is a pure function of the spec. pillars: (x, y, radius) metres,
    obstacles of the rendered hall. texels_per_m ... light_falloff: the rendered hall's
    textures and lighting (episervo_sim.render.hall.HallScene).
    """

    half_x: float = 20.0
    half_y: float = 20.0
    points_per_wall: int = 75
    z_min: float = 0.2
    z_max: float = 4.0
    seed: int = 0
    height: float = 4.0
    pillars: tuple[tuple[float, float, float], ...] = ()
    texels_per_m: float = 64.0
    floor_texels_per_m: float = 32.0
    texture: str = "blobs"
    wall_gains: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    floor_gain: float = 1.0
    ceiling_gain: float = 1.0
    light_falloff: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "pillars", tuple(tuple(float(v) for v in p) for p in self.pillars))
        object.__setattr__(self, "wall_gains", tuple(float(v) for v in self.wall_gains))
        for p in self.pillars:
            if len(p) != 3:
                raise ValueError(f"a pillar is [x, y, radius], got {list(p)}")


def hall_points(spec: HallSpec) -> np.ndarray:
    """(N, 3) feature points on the four walls in the world frame, metres (N = 4 * per wall)."""
    rng = np.random.default_rng(spec.seed)
    n = spec.points_per_wall
    out = []
    for axis, sign in ((0, 1), (0, -1), (1, 1), (1, -1)):
        along = spec.half_y if axis == 0 else spec.half_x
        p = np.empty((n, 3))
        p[:, axis] = sign * (spec.half_x if axis == 0 else spec.half_y)
        p[:, 1 - axis] = rng.uniform(-along, along, n)
        p[:, 2] = rng.uniform(spec.z_min, spec.z_max, n)
        out.append(p)
    return np.concatenate(out)


def hall_scene(spec: HallSpec):
    """The renderer's scene for this hall (import here: rendering needs OpenCV)."""
    from .render.hall import HallScene, Pillar

    return HallScene(
        half_x=spec.half_x,
        half_y=spec.half_y,
        height=spec.height,
        pillars=tuple(Pillar(*p) for p in spec.pillars),
        texels_per_m=spec.texels_per_m,
        floor_texels_per_m=spec.floor_texels_per_m,
        seed=spec.seed,
        texture=spec.texture,
        wall_gains=spec.wall_gains,
        floor_gain=spec.floor_gain,
        ceiling_gain=spec.ceiling_gain,
        light_falloff=spec.light_falloff,
    )
