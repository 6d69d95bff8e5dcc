"""Scene points for the ideal-feature simulation: a rectangular hall with features on its walls,
and, in a building, on the faces of its interior walls and boxes (episervo_sim.floorplan)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .floorplan import FloorPlan, Room, build_plan, inside_solids


@dataclass(frozen=True, kw_only=True)
class HallSpec:
    """A hall centred on the world origin.

    half_x, half_y: half extents, metres (walls at x = +/-half_x, y = +/-half_y).
    points_per_wall: features per wall. z_min, z_max: feature heights above the floor, metres.
    seed: the feature layout is a pure function of the spec. pillars: (x, y, radius) metres,
    obstacles of the rendered hall. texels_per_m ... light_falloff: the rendered hall's
    textures and lighting (episervo_sim.render.hall.HallScene).

    A building (episervo_sim.floorplan, all floor to ceiling): walls, interior walls'
    centre lines [x0, y0, x1, y1] of wall_thickness; doors [x, y, width], floor-to-ceiling
    gaps cut from the wall whose centre line passes (x, y); boxes [x, y, half_w, half_d],
    axis-aligned; rooms, {rect, texture, gain, name}: the faces facing into a room take its
    texture and gain. With walls or boxes, the scene points lie on every face (the outer
    walls and the solids' faces) at points_per_m per metre of face, instead of
    points_per_wall on each outer wall.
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
    walls: tuple[tuple[float, float, float, float], ...] = ()
    wall_thickness: float = 0.12
    doors: tuple[tuple[float, float, float], ...] = ()
    boxes: tuple[tuple[float, float, float, float], ...] = ()
    rooms: tuple[Room, ...] = ()
    points_per_m: float = 10.0

    def __post_init__(self):
        object.__setattr__(self, "pillars", tuple(tuple(float(v) for v in p) for p in self.pillars))
        object.__setattr__(self, "wall_gains", tuple(float(v) for v in self.wall_gains))
        for p in self.pillars:
            if len(p) != 3:
                raise ValueError(f"a pillar is [x, y, radius], got {list(p)}")
        for k in ("walls", "doors", "boxes"):
            v = getattr(self, k)
            if not isinstance(v, (list, tuple)):
                raise ValueError(f"world.{k} must be a list of lists, got {v!r}")
            object.__setattr__(self, k, tuple(tuple(e) if isinstance(e, list) else e for e in v))
        if not isinstance(self.rooms, (list, tuple)):
            raise ValueError(f"world.rooms must be a list of tables, got {self.rooms!r}")
        plan = build_plan(**self._plan_args())  # checks every entry, names the bad one
        object.__setattr__(self, "rooms", plan.rooms)
        if not self.points_per_m > 0:
            raise ValueError(f"world.points_per_m must be > 0, got {self.points_per_m!r}")

    def _plan_args(self) -> dict:
        return dict(
            half_x=self.half_x,
            half_y=self.half_y,
            walls=self.walls,
            thickness=self.wall_thickness,
            doors=self.doors,
            boxes=self.boxes,
            rooms=self.rooms,
            pillars=self.pillars,
            texture=self.texture,
        )

    @property
    def is_building(self) -> bool:
        """Interior walls or boxes: the points lie on every face (:func:`hall_points`)."""
        return bool(self.walls or self.boxes)


@functools.lru_cache(maxsize=16)
def floor_plan(spec: HallSpec) -> FloorPlan:
    """The spec's solids, faces and pillars (episervo_sim.floorplan), built once per spec:
    what hides points from the ideal camera and stops the base. In a hall without walls or
    boxes (paper, warehouse) the pillars stand in the rendered hall only, as they always
    have: the plan is the outer walls alone, and the ideal world sees through its pillars."""
    args = spec._plan_args()
    return build_plan(**(args if spec.is_building else dict(args, pillars=())))


def hall_points(spec: HallSpec) -> np.ndarray:
    """(N, 3) feature points on the four walls in the world frame, metres (N = 4 * per wall);
    in a building, on every face (:func:`building_points`)."""
    if spec.is_building:
        return building_points(spec)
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


def building_points(spec: HallSpec) -> np.ndarray:
    """(N, 3) points on the outer walls and every face of the solids, metres: uniform along
    each face at ``points_per_m`` (rounded) and in height between z_min and z_max, a pure
    function of the seed; points inside another solid (where walls meet) are left out."""
    plan = floor_plan(spec)
    hx, hy = spec.half_x, spec.half_y
    outer = [(hx, -hy, hx, hy), (-hx, hy, -hx, -hy), (hx, hy, -hx, hy), (-hx, -hy, hx, -hy)]
    segs = np.vstack([np.array(outer), plan.faces[plan.face_solid >= 0]])
    rng = np.random.default_rng(spec.seed)
    out = []
    for x0, y0, x1, y1 in segs:
        n = int(round(np.hypot(x1 - x0, y1 - y0) * spec.points_per_m))
        s = rng.uniform(0.0, 1.0, n)
        z = rng.uniform(spec.z_min, spec.z_max, n)
        out.append(np.column_stack([x0 + s * (x1 - x0), y0 + s * (y1 - y0), z]))
    p = np.concatenate(out)
    keep = (np.abs(p[:, 0]) <= hx) & (np.abs(p[:, 1]) <= hy)
    keep &= ~inside_solids(plan, p[:, :2], margin=-1e-6)
    return p[keep]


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
        plan=floor_plan(spec) if spec.is_building else None,
    )
