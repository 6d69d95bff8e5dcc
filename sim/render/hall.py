"""The textured hall: four walls, floor, ceiling and pillars, with one texture atlas.

World frame: z up, the hall centred on the origin, walls at x = +/-half_x and y = +/-half_y,
floor z = 0, ceiling z = height. Pillars are vertical cylinders from floor to ceiling; a
building's interior walls and boxes (episervo_sim.floorplan) are vertical faces from floor to
ceiling too, its doorways floor-to-ceiling gaps, each face with its own band. Every
vertical surface has a texture coordinate U (metres along it) and z; floor and ceiling are
textured by (x, y). All textures live in one atlas image so a frame is one ``cv2.remap``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from episervo.errors import ConfigError

from ..floorplan import FloorPlan, inside_solids
from .texture import blob_texture, panel_texture

GAP = 4  # texels between atlas bands (no bilinear bleeding)


@dataclass(frozen=True)
class Pillar:
    """A vertical cylinder: centre (x, y) metres, radius metres."""

    x: float
    y: float
    radius: float


@dataclass(frozen=True, kw_only=True)
class HallScene:
    """half_x, half_y, height: hall extents, metres. pillars: tuple of Pillar.
    texels_per_m: wall and pillar texture resolution; floor_texels_per_m: floor and ceiling.
    seed: the textures are a pure function of the scene. texture: "blobs" (dead leaves) or
    "panels" (shelving, posters, stripes) on the walls. Lighting, baked into the textures:
    wall_gains (4,) brightness of the walls x+, x-, y+, y- (1 = as drawn), floor_gain and
    ceiling_gain, and light_falloff, the fraction by which a wall darkens from the ceiling
    down to the floor (lamps overhead)."""

    half_x: float = 20.0
    half_y: float = 20.0
    height: float = 4.0
    pillars: tuple[Pillar, ...] = ()
    texels_per_m: float = 64.0
    floor_texels_per_m: float = 32.0
    seed: int = 0
    texture: str = "blobs"
    wall_gains: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    floor_gain: float = 1.0
    ceiling_gain: float = 1.0
    light_falloff: float = 0.0
    plan: FloorPlan | None = None  # a building's solids; their faces come after the pillars


TEXTURES = ("blobs", "panels")


@dataclass(kw_only=True)
class SceneAtlas:
    """A built scene: the atlas and where each surface sits in it.

    atlas_bgr (H, W, 3) and atlas_gray (H, W) uint8. vertical_offsets (S, 2) atlas (x, y) of U=0
    at the top (z = height) of each vertical surface: 0..3 the walls x+, x-, y+, y-, then the
    pillars, then the plan's faces (each textured and lit by its room). faces: (F, 4) the
    plan's face segments, metres (episervo_sim.floorplan.FloorPlan.faces).
    floor_offset / ceiling_offset: atlas (x, y) of the corner (-half_x, -half_y).
    """

    scene: HallScene
    atlas_bgr: np.ndarray
    atlas_gray: np.ndarray
    vertical_offsets: np.ndarray
    floor_offset: tuple[float, float]
    ceiling_offset: tuple[float, float]
    pillar_xyr: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    faces: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))


def _check_scene(scene: HallScene) -> None:
    """ConfigError naming the first bad value of ``scene``."""
    if scene.half_x <= 0 or scene.half_y <= 0 or scene.height <= 0:
        raise ConfigError(f"hall extents must be > 0, got {scene}", key="world")
    for p in scene.pillars:
        if (
            p.radius <= 0
            or abs(p.x) + p.radius >= scene.half_x
            or abs(p.y) + p.radius >= scene.half_y
        ):
            raise ConfigError(
                f"pillar {p} must have a radius > 0 and lie inside the hall", key="world.pillars"
            )
    if scene.texture not in TEXTURES:
        raise ConfigError(
            f"texture must be one of {TEXTURES}, got {scene.texture!r}", key="world.texture"
        )
    if len(scene.wall_gains) != 4 or not all(g > 0 for g in scene.wall_gains):
        raise ConfigError(
            f"wall_gains must be 4 numbers > 0, got {scene.wall_gains}", key="world.wall_gains"
        )
    if not 0 <= scene.light_falloff < 1:
        raise ConfigError(
            f"light_falloff must be in [0, 1), got {scene.light_falloff}", key="world.light_falloff"
        )


def build_scene(scene: HallScene) -> SceneAtlas:
    """Generate the textures and pack them into one atlas (about 0.3 s for the default hall)."""
    _check_scene(scene)
    rng = np.random.default_rng(scene.seed)
    t, ft = scene.texels_per_m, scene.floor_texels_per_m
    wall_tex = blob_texture if scene.texture == "blobs" else panel_texture
    band_h = int(math.ceil(scene.height * t))
    lengths = [2 * scene.half_y, 2 * scene.half_y, 2 * scene.half_x, 2 * scene.half_x]
    lengths += [2 * math.pi * p.radius for p in scene.pillars]
    plan = scene.plan
    faces = plan.faces if plan is not None else np.zeros((0, 4))
    face_len = np.hypot(faces[:, 2] - faces[:, 0], faces[:, 3] - faces[:, 1])
    n_round = len(lengths)
    lengths += [float(v) for v in face_len]
    tiles, offsets = [], []
    x, y = GAP, GAP
    row_h = 0
    max_w = int(math.ceil(max(lengths[:4] + lengths[n_round:]) * t)) + 2 * GAP
    # brightness down a wall: 1 at the ceiling, 1 - light_falloff at the floor
    shade = (1.0 - scene.light_falloff * np.linspace(0.0, 1.0, band_h))[:, None, None]
    for i, L in enumerate(lengths):
        w = int(math.ceil(L * t)) + 2
        if x + w > max_w:
            x, y = GAP, y + row_h + GAP
            row_h = 0
        if i >= n_round:  # a face of the plan: its room's texture and light
            assert plan is not None
            f = i - n_round
            face_tex = blob_texture if plan.face_texture[f] == "blobs" else panel_texture
            tex, gain = face_tex(w, band_h, t, rng), float(plan.face_gain[f])
        else:
            tex = wall_tex(w, band_h, t, rng) if i < 4 else blob_texture(w, band_h, t, rng)
            gain = scene.wall_gains[i] if i < 4 else float(np.mean(scene.wall_gains))
        if gain != 1.0 or scene.light_falloff:
            tex = np.clip(tex * (gain * shade), 0, 255).astype(np.uint8)
        tiles.append((x, y, tex))
        offsets.append((x, y))
        x += w + GAP
        row_h = max(row_h, band_h)
    y += row_h + GAP
    fw, fh = int(math.ceil(2 * scene.half_x * ft)) + 2, int(math.ceil(2 * scene.half_y * ft)) + 2
    floor_xy = (GAP, y)
    ceil_xy = (GAP + fw + GAP, y) if 2 * fw + 3 * GAP <= max_w else (GAP, y + fh + GAP)
    # floor and ceiling are seen at grazing angles: coarse shapes only, so they do not alias
    for xy, gain in ((floor_xy, scene.floor_gain), (ceil_xy, scene.ceiling_gain)):
        tex = blob_texture(fw, fh, ft, rng, density=0.3, min_size_m=0.25, max_size_m=2.0)
        if gain != 1.0:
            tex = np.clip(tex * gain, 0, 255).astype(np.uint8)
        tiles.append((*xy, tex))
    W = max(max_w, ceil_xy[0] + fw + GAP)
    H = max(ty + im.shape[0] for _, ty, im in tiles) + GAP
    atlas = np.zeros((H, W, 3), np.uint8)
    for tx, ty, im in tiles:
        atlas[ty : ty + im.shape[0], tx : tx + im.shape[1]] = im
    import cv2

    gray = cv2.cvtColor(atlas, cv2.COLOR_BGR2GRAY)
    pxyr = np.array([[p.x, p.y, p.radius] for p in scene.pillars], dtype=np.float64)
    return SceneAtlas(
        scene=scene,
        atlas_bgr=atlas,
        atlas_gray=gray,
        vertical_offsets=np.array(offsets, dtype=np.float64),
        floor_offset=floor_xy,
        ceiling_offset=ceil_xy,
        pillar_xyr=pxyr.reshape(-1, 3),
        faces=np.array(faces, dtype=np.float64).reshape(-1, 4),
    )


def cast_vertical(
    sa: SceneAtlas,
    px: float,
    py: float,
    alpha: np.ndarray,
    cos_sin: tuple[np.ndarray, np.ndarray] | None = None,
    circle_from: float | None = None,
):
    """Horizontal ray cast from (px, py) along world azimuths ``alpha`` (K,), radians.

    cos_sin: precomputed (cos(alpha), sin(alpha)). circle_from: given when ``alpha`` is a full
    circle of K equally spaced azimuths, ``alpha[k] = circle_from + 2 pi k / K``; each pillar
    is then tested only on the azimuths that can meet it (else on every ray).
    Returns (D, S, U): distance to the first vertical surface, metres; its index (walls 0..3,
    pillars 4.., then the plan's faces); and the texture coordinate U along it, metres.
    """
    sc = sa.scene
    c, s = cos_sin if cos_sin is not None else (np.cos(alpha), np.sin(alpha))
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c != 0, (np.where(c > 0, sc.half_x, -sc.half_x) - px) / c, np.inf)
        ty = np.where(s != 0, (np.where(s > 0, sc.half_y, -sc.half_y) - py) / s, np.inf)
    use_x = tx <= ty
    D = np.where(use_x, tx, ty)
    S = np.where(use_x, np.where(c > 0, 0, 1), np.where(s > 0, 2, 3)).astype(np.int32)
    hx, hy = px + D * c, py + D * s
    U = np.where(
        use_x,
        np.where(c > 0, hy + sc.half_y, sc.half_y - hy),
        np.where(s > 0, sc.half_x - hx, hx + sc.half_x),
    )
    K = len(alpha)
    for i, (qx, qy, r) in enumerate(sa.pillar_xyr):
        ox, oy = px - qx, py - qy
        dist = math.hypot(ox, oy)
        if circle_from is None:
            idx = np.arange(K)
        else:
            # azimuths that can meet the pillar: within asin(r / dist) of its bearing
            beta = math.atan2(-oy, -ox) - circle_from
            gam = math.asin(min(1.0, r / dist)) + 2 * math.pi / K
            k_lo = int(math.floor((beta - gam) * K / (2 * math.pi)))
            k_hi = int(math.ceil((beta + gam) * K / (2 * math.pi)))
            idx = np.arange(k_lo, k_hi + 1) % K
        ci, si = c[idx], s[idx]
        b = ci * ox + si * oy
        disc = b * b - (ox * ox + oy * oy - r * r)
        ok = disc > 0
        t = -b - np.sqrt(np.where(ok, disc, 0.0))
        hit = ok & (t > 0) & (t < D[idx])
        idx, t = idx[hit], t[hit]
        D[idx] = t
        S[idx] = 4 + i
        ang = np.arctan2(oy + t * s[idx], ox + t * c[idx])
        U[idx] = np.mod(ang, 2 * np.pi) * r
    if len(sa.faces):
        _cast_faces(sa.faces, 4 + len(sa.pillar_xyr), px, py, c, s, (D, S, U), circle_from)
    return D, S, U


def _face_rays(
    f: np.ndarray, px: float, py: float, c: np.ndarray, s: np.ndarray, circle_from: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """(ray, face) index pairs to test: each face turned towards (px, py), on the azimuths
    its ends span seen from there (+- one ray), with the rays as :func:`cast_vertical` has
    them; (F, 4) segments ``f``."""
    ax, ay = f[:, 0] - px, f[:, 1] - py
    bx, by = f[:, 2] - px, f[:, 3] - py
    front = np.flatnonzero(ax * (by - ay) - ay * (bx - ax) < 0)
    # a face turned towards the eye is seen clockwise from a to b: its window is b -> a
    ta = np.arctan2(by[front], bx[front])
    w = np.mod(np.arctan2(ay[front], ax[front]) - ta, 2 * math.pi)
    K = len(c)
    if circle_from is not None:
        k_lo = np.floor((ta - circle_from) * K / (2 * math.pi)).astype(np.int64) - 1
        n = np.ceil(w * K / (2 * math.pi)).astype(np.int64) + 3
        starts = np.cumsum(n) - n
        off = np.arange(int(n.sum())) - np.repeat(starts, n)
        return (np.repeat(k_lo, n) + off) % K, np.repeat(front, n)
    alpha = np.arctan2(s, c)
    rays, faces = [], []
    for j, a0, wj in zip(front, ta, w):
        rel = np.mod(alpha - a0 + 1e-9, 2 * math.pi)
        k = np.flatnonzero(rel <= wj + 2e-9)
        rays.append(k)
        faces.append(np.full(len(k), j))
    if not rays:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(rays), np.concatenate(faces)


def _cast_faces(f, first_index, px, py, c, s, dsu, circle_from) -> None:
    """Bring the plan's faces ``f`` (F, 4) into the cast ``dsu`` = (D, S, U) in place: a ray
    takes the nearest face it meets closer than what it had; S = first_index + face."""
    D, S, U = dsu
    ray, face = _face_rays(f, px, py, c, s, circle_from)
    ci, si = c[ray], s[ray]
    ax, ay = f[face, 0] - px, f[face, 1] - py
    ex, ey = f[face, 2] - f[face, 0], f[face, 3] - f[face, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        den = ci * ey - si * ex
        t = (ax * ey - ay * ex) / den
        u = (ax * si - ay * ci) / den
    hit = np.flatnonzero((t > 0) & (u >= 0) & (u <= 1) & (t < D[ray]))
    if not len(hit):
        return
    nearest = D.copy()
    np.minimum.at(nearest, ray[hit], t[hit])
    win = hit[t[hit] == nearest[ray[hit]]]
    pick = np.full(len(D), -1, np.int64)
    pick[ray[win]] = win  # one pair per ray (of a tie at a corner, either face)
    r = np.flatnonzero(pick >= 0)
    first = pick[r]
    D[r] = t[first]
    S[r] = first_index + face[first]
    U[r] = u[first] * np.hypot(ex[first], ey[first])


def check_pose_in_hall(sa: SceneAtlas, pose, margin: float = 0.05) -> None:
    """Raise ConfigError if the robot position is outside the hall or inside a pillar, wall
    or box."""
    x, y = pose[0], pose[1]
    sc = sa.scene
    if abs(x) >= sc.half_x - margin or abs(y) >= sc.half_y - margin:
        raise ConfigError(
            f"pose ({x:.3f}, {y:.3f}) is outside the hall (+/-{sc.half_x}, +/-{sc.half_y} m)",
            key="pose",
        )
    for qx, qy, r in sa.pillar_xyr:
        if math.hypot(x - qx, y - qy) <= r + margin:
            raise ConfigError(
                f"pose ({x:.3f}, {y:.3f}) is inside the pillar at ({qx}, {qy}) r={r}", key="pose"
            )
    plan = sc.plan
    if plan is not None and plan.solids and inside_solids(plan, np.array([[x, y]]), margin)[0]:
        from ..floorplan import clearance

        what = clearance(plan, np.array([[x, y]]))[1][0]
        raise ConfigError(f"pose ({x:.3f}, {y:.3f}) is inside the {what}", key="pose")
