"""A building's floor plan: interior walls with doorways cut from them, boxes and pillars, as
solids standing from floor to ceiling, and the three questions asked of them.

World frame, metres, z up, the hall centred on the origin with its outer walls at
x = +/-half_x, y = +/-half_y. Everything in the plan is vertical from floor to ceiling (the
renderer's 2.5-D model): an interior wall is a slab of ``thickness`` around its centre line
(extended at both ends by half the thickness less a millimetre: walls meeting at a corner
close it, and a wall that ends on another ends inside it, not on its face), a
doorway is a floor-to-ceiling gap cut from the one wall whose centre line passes through it,
a box is an axis-aligned block (shelves, cabinets). Each solid is an oriented rectangle; its
four faces are segments in counter-clockwise order, so a face's outward normal is
(dy, -dx) / length.

- :func:`occluded`: which scene points a viewpoint cannot see (a face or pillar in between);
- :func:`disc_hit`: what a robot disc at a position overlaps (a solid, a pillar, an outer wall);
- :func:`clearance`: the distance from positions to the nearest obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

TEXTURES = ("blobs", "panels")
BURIED_M = 1e-3  # a wall's ends reach half its thickness less this beyond its centre line


@dataclass(frozen=True)
class Room:
    """rect: (x0, y0, x1, y1) metres, x0 < x1, y0 < y1. Faces that face into it take its
    texture (None: the world's) and gain (brightness, 1 = as drawn). name: for messages."""

    rect: tuple[float, float, float, float]
    texture: str | None = None
    gain: float = 1.0
    name: str = ""

    def contains(self, x: float, y: float) -> bool:
        x0, y0, x1, y1 = self.rect
        return x0 <= x <= x1 and y0 <= y <= y1


@dataclass(frozen=True, kw_only=True)
class Solid:
    """An oriented rectangle from floor to ceiling: centre (cx, cy), unit axis (ux, uy),
    half extents (a along the axis, b across), metres; label names it in messages."""

    cx: float
    cy: float
    ux: float
    uy: float
    a: float
    b: float
    label: str

    def corners(self) -> np.ndarray:
        """(4, 2) corners, counter-clockwise."""
        u = np.array([self.ux, self.uy])
        v = np.array([-self.uy, self.ux])
        c = np.array([self.cx, self.cy])
        return np.array(
            [
                c - self.a * u - self.b * v,
                c + self.a * u - self.b * v,
                c + self.a * u + self.b * v,
                c - self.a * u + self.b * v,
            ]
        )


@dataclass(frozen=True, eq=False, kw_only=True)
class FloorPlan:
    """The solids and their faces. faces: (F, 4) segments (x0, y0, x1, y1), metres, four per
    solid in its order; face_solid (F,) the solid of each; face_texture (F,) and face_gain
    (F,) from the rooms; pillars (P, 3) x, y, radius; rooms as given."""

    half_x: float
    half_y: float
    solids: tuple[Solid, ...] = ()
    pillars: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    rooms: tuple[Room, ...] = ()
    faces: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    face_solid: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    face_texture: tuple[str, ...] = ()
    face_gain: np.ndarray = field(default_factory=lambda: np.zeros(0))
    doors: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # gaps' centre lines

    @property
    def has_obstacles(self) -> bool:
        return bool(self.solids) or len(self.pillars) > 0

    def room_at(self, x: float, y: float) -> Room | None:
        """The first room whose rect holds (x, y), or None."""
        return next((r for r in self.rooms if r.contains(x, y)), None)

    def _rects(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = self.solids
        c = np.array([[q.cx, q.cy] for q in s]).reshape(-1, 2)
        u = np.array([[q.ux, q.uy] for q in s]).reshape(-1, 2)
        h = np.array([[q.a, q.b] for q in s]).reshape(-1, 2)
        return c, u, h


def _numbers(entry, n: int, what: str, form: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in entry)
    except (TypeError, ValueError):
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        shown = list(entry) if isinstance(entry, tuple) else entry
        raise ValueError(f"{what} = {shown!r}: expected {form}")
    return vals


def build_plan(
    *,
    half_x: float,
    half_y: float,
    walls=(),
    thickness: float = 0.12,
    doors=(),
    boxes=(),
    rooms=(),
    pillars=(),
    texture: str = "blobs",
) -> FloorPlan:
    """The plan of a [world] table's entries. Raises ValueError naming the bad entry
    (``world.walls[2] = ...: ...``)."""
    if not thickness > 0:
        raise ValueError(f"world.wall_thickness must be > 0, got {thickness!r}")
    hx, hy = half_x + 1e-9, half_y + 1e-9
    lines = []
    for i, w in enumerate(walls):
        what = f"world.walls[{i}]"
        x0, y0, x1, y1 = _numbers(w, 4, what, "[x0, y0, x1, y1], its centre line in metres")
        length = math.hypot(x1 - x0, y1 - y0)
        if length == 0 or max(abs(x0), abs(x1)) > hx or max(abs(y0), abs(y1)) > hy:
            raise ValueError(f"{what} = {list(w)}: must have a length and lie inside the hall")
        lines.append((x0, y0, (x1 - x0) / length, (y1 - y0) / length, length))
    cuts, gaps = _cut_doors(doors, lines, walls)
    solids = []
    h = thickness / 2
    for j, (x0, y0, ux, uy, length) in enumerate(lines):
        ext = h - BURIED_M  # a wall ending on another ends inside it, not on its face
        edges = [-ext] + [v for c in sorted(cuts[j]) for v in c] + [length + ext]
        for k in range(0, len(edges), 2):
            a, b = edges[k], edges[k + 1]
            if b - a > 1e-6:
                m = (a + b) / 2
                label = f"wall {j} {list(walls[j])}"
                solids.append(
                    Solid(
                        cx=x0 + m * ux,
                        cy=y0 + m * uy,
                        ux=ux,
                        uy=uy,
                        a=(b - a) / 2,
                        b=h,
                        label=label,
                    )
                )
    for i, bx in enumerate(boxes):
        what = f"world.boxes[{i}]"
        x, y, a, b = _numbers(bx, 4, what, "[x, y, half_w, half_d] in metres")
        if not (a > 0 and b > 0 and abs(x) + a < half_x and abs(y) + b < half_y):
            raise ValueError(f"{what} = {list(bx)}: half sizes > 0, inside the hall")
        solids.append(
            Solid(cx=x, cy=y, ux=1.0, uy=0.0, a=a, b=b, label=f"box {i} at ({x:g}, {y:g})")
        )
    room_list = tuple(_room(i, r, texture) for i, r in enumerate(rooms))
    plan = FloorPlan(
        half_x=half_x,
        half_y=half_y,
        solids=tuple(solids),
        pillars=np.array(pillars, dtype=np.float64).reshape(-1, 3),
        rooms=room_list,
        doors=np.array(gaps, dtype=np.float64).reshape(-1, 4),
    )
    return _with_faces(plan, texture)


def _cut_doors(doors, lines, walls):
    """Where each door cuts its wall: per wall the (start, end) distances along its centre
    line, metres, and each door's gap segment (x0, y0, x1, y1). ValueError names a door that
    is on no wall's centre line or on several, does not fit, or overlaps another."""
    cuts: list[list[tuple[float, float]]] = [[] for _ in lines]
    gaps: list[tuple[float, float, float, float]] = []
    for i, d in enumerate(doors):
        what = f"world.doors[{i}]"
        x, y, width = _numbers(d, 3, what, "[x, y, width] in metres, on a wall's centre line")
        on = []
        for j, (x0, y0, ux, uy, length) in enumerate(lines):
            s = (x - x0) * ux + (y - y0) * uy
            if abs((x - x0) * uy - (y - y0) * ux) <= 1e-6 and -1e-9 <= s <= length + 1e-9:
                on.append((j, s))
        if len(on) != 1:
            where = "no wall's" if not on else f"{len(on)} walls' ({[j for j, _ in on]})"
            raise ValueError(f"{what} = {list(d)}: on {where} centre line; a door is on one")
        j, s = on[0]
        if not (width > 0 and s - width / 2 >= 0 and s + width / 2 <= lines[j][4]):
            raise ValueError(
                f"{what} = {list(d)}: the width must be > 0 and the door fit within wall {j} "
                f"{list(walls[j])}"
            )
        if any(s - width / 2 < b and a < s + width / 2 for a, b in cuts[j]):
            raise ValueError(f"{what} = {list(d)}: overlaps another door of wall {j}")
        cuts[j].append((s - width / 2, s + width / 2))
        ux, uy = lines[j][2], lines[j][3]
        gaps.append(
            (x - ux * width / 2, y - uy * width / 2, x + ux * width / 2, y + uy * width / 2)
        )
    return cuts, gaps


def _room(i: int, r, default_texture: str) -> Room:
    what = f"world.rooms[{i}]"
    if isinstance(r, Room):
        return r
    if not isinstance(r, dict) or "rect" not in r:
        raise ValueError(f"{what} = {r!r}: expected {{rect = [x0, y0, x1, y1], ...}}")
    bad = sorted(set(r) - {"rect", "texture", "gain", "name"})
    if bad:
        raise ValueError(f"{what}: unknown key(s) {bad}; known: gain, name, rect, texture")
    x0, y0, x1, y1 = _numbers(r["rect"], 4, f"{what}.rect", "[x0, y0, x1, y1] in metres")
    tex = r.get("texture", default_texture)
    gain = r.get("gain", 1.0)
    if not (x0 < x1 and y0 < y1) or tex not in TEXTURES or not float(gain) > 0:
        raise ValueError(
            f"{what} = {r!r}: rect with x0 < x1 and y0 < y1, texture one of {TEXTURES}, gain > 0"
        )
    return Room((x0, y0, x1, y1), str(tex), float(gain), str(r.get("name", f"room {i}")))


SKIN_M = 1e-6  # a room's skin on the outer wall lies this far inside it


def _with_faces(plan: FloorPlan, texture: str) -> FloorPlan:
    """The plan with its faces, each textured and lit by the room it faces into; then each
    room's skins: where its rect runs along an outer wall, a face just inside that wall,
    turned into the room, that the renderer draws in the room's texture and light (solid
    -1: it hides nothing and holds no ideal points, which the outer walls keep)."""
    segs, owner, tex, gain = [], [], [], []
    for i, s in enumerate(plan.solids):
        c = s.corners()
        for k in range(4):
            (ax, ay), (bx, by) = c[k], c[(k + 1) % 4]
            L = math.hypot(bx - ax, by - ay)
            mx, my = (ax + bx) / 2 + 0.01 * (by - ay) / L, (ay + by) / 2 - 0.01 * (bx - ax) / L
            room = plan.room_at(mx, my)
            segs.append((ax, ay, bx, by))
            owner.append(i)
            tex.append(room.texture if room is not None and room.texture else texture)
            gain.append(room.gain if room is not None else 1.0)
    hx, hy, e = plan.half_x, plan.half_y, SKIN_M
    for room in plan.rooms:
        x0, y0, x1, y1 = room.rect
        a, b, c, d = max(x0, -hx), max(y0, -hy), min(x1, hx), min(y1, hy)
        skins = [
            (c, -hy + e, a, -hy + e) if y0 <= -hy else None,  # outward normal +y
            (hx - e, d, hx - e, b) if x1 >= hx else None,  # -x
            (a, hy - e, c, hy - e) if y1 >= hy else None,  # -y
            (-hx + e, b, -hx + e, d) if x0 <= -hx else None,  # +x
        ]
        for seg in skins:
            if seg is not None and math.hypot(seg[2] - seg[0], seg[3] - seg[1]) > 1e-6:
                segs.append(seg)
                owner.append(-1)
                tex.append(room.texture or texture)
                gain.append(room.gain)
    return FloorPlan(
        half_x=plan.half_x,
        half_y=plan.half_y,
        solids=plan.solids,
        pillars=plan.pillars,
        rooms=plan.rooms,
        faces=np.array(segs, dtype=np.float64).reshape(-1, 4),
        face_solid=np.array(owner, dtype=np.int64),
        face_texture=tuple(tex),
        face_gain=np.array(gain, dtype=np.float64),
        doors=plan.doors,
    )


def inside_solids(plan: FloorPlan, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(N,) bool: positions (N, 2) within ``margin`` metres of a solid (inside it for 0)."""
    return _rect_distance(plan, xy).min(axis=1, initial=np.inf) < margin


def _rect_distance(plan: FloorPlan, xy: np.ndarray) -> np.ndarray:
    """(N, R) signed distance from positions (N, 2) to each solid, metres (< 0 inside)."""
    c, u, h = plan._rects()
    d = np.asarray(xy, dtype=np.float64).reshape(-1, 1, 2) - c[None]
    la = np.abs(d[..., 0] * u[:, 0] + d[..., 1] * u[:, 1]) - h[:, 0]
    lb = np.abs(-d[..., 0] * u[:, 1] + d[..., 1] * u[:, 0]) - h[:, 1]
    out = np.hypot(np.maximum(la, 0), np.maximum(lb, 0))
    return np.where((la < 0) & (lb < 0), np.maximum(la, lb), out)


def clearance(plan: FloorPlan, xy: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Distance (N,) metres from positions (N, 2) to the nearest solid, pillar or outer wall,
    and what that is for each (its label)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    cols = [_rect_distance(plan, xy)]
    labels = [s.label for s in plan.solids]
    if len(plan.pillars):
        p = plan.pillars
        cols.append(np.hypot(xy[:, :1] - p[:, 0], xy[:, 1:] - p[:, 1]) - p[:, 2])
        labels += [f"pillar at ({x:g}, {y:g})" for x, y, _ in p]
    hx, hy = plan.half_x, plan.half_y
    cols.append(np.column_stack([hx - xy[:, 0], hx + xy[:, 0], hy - xy[:, 1], hy + xy[:, 1]]))
    labels += [f"outer wall {n}" for n in ("x+", "x-", "y+", "y-")]
    d = np.concatenate(cols, axis=1)
    k = np.argmin(d, axis=1)
    return d[np.arange(len(xy)), k], [labels[i] for i in k]


def disc_hit(plan: FloorPlan, x: float, y: float, radius: float) -> str | None:
    """What a disc of ``radius`` metres at (x, y) overlaps (its label), or None."""
    d, what = clearance(plan, np.array([[x, y]]))
    return what[0] if d[0] < radius else None


def normals_at(plan: FloorPlan, points_xy: np.ndarray) -> np.ndarray:
    """(N, 2) the outward unit normal of the face (of a solid, or an outer wall, turned
    into the hall) each point (N, 2) lies on, within 1 um; (0, 0) for a point on none."""
    q = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    hx, hy = plan.half_x, plan.half_y
    outer = np.array(
        [(hx, -hy, hx, hy), (-hx, hy, -hx, -hy), (hx, hy, -hx, hy), (-hx, -hy, hx, -hy)]
    )
    f = np.vstack([outer, plan.faces[plan.face_solid >= 0]])
    e = f[:, 2:] - f[:, :2]
    L = np.hypot(e[:, 0], e[:, 1])
    n = np.column_stack([e[:, 1], -e[:, 0]]) / L[:, None]
    n[:4] *= -1  # the outer walls are seen from inside
    w = q[:, None, :] - f[None, :, :2]  # (N, F, 2)
    u = np.clip((w[..., 0] * e[:, 0] + w[..., 1] * e[:, 1]) / L**2, 0.0, 1.0)
    d = np.hypot(w[..., 0] - u * e[:, 0], w[..., 1] - u * e[:, 1])
    k = np.argmin(d, axis=1)
    return np.where(d[np.arange(len(q)), k][:, None] < 1e-6, n[k], 0.0)


def occluded(
    plan: FloorPlan, eye_xy, points_xy: np.ndarray, normals: np.ndarray | None = None
) -> np.ndarray:
    """(N,) bool: the scene points (N, 2) (on faces or outer walls) that a face of a solid or
    a pillar hides from ``eye_xy`` (the mirror's position; everything is vertical, so the
    plan view decides). Only the faces turned towards the eye can hide anything (a line of
    sight enters a solid through one of them); a point's own face meets its line of sight at
    its end, not before it. normals: (N, 2) from :func:`normals_at`, if given: a point on a
    face turned away from the eye is hidden without a test (the same answer, sooner)."""
    px, py = float(eye_xy[0]), float(eye_xy[1])
    q = np.asarray(points_xy, dtype=np.float64)
    if normals is not None:
        away = normals[:, 0] * (px - q[:, 0]) + normals[:, 1] * (py - q[:, 1]) <= 0
        away &= np.any(normals != 0, axis=1)
        test = np.flatnonzero(~away)
        hidden = away.copy()
        hidden[test] = occluded(plan, eye_xy, q[test])
        return hidden
    dx, dy = q[:, 0] - px, q[:, 1] - py
    hidden = np.zeros(len(q), bool)
    f = plan.faces[plan.face_solid >= 0]  # not the rooms' skins
    if len(f):
        ex, ey = f[:, 2] - f[:, 0], f[:, 3] - f[:, 1]
        ax, ay = f[:, 0] - px, f[:, 1] - py
        front = ax * ey - ay * ex < 0  # the eye on the outward side: n . (eye - a) > 0
        ax, ay, ex, ey = ax[front], ay[front], ex[front], ey[front]
        den = dx[:, None] * ey - dy[:, None] * ex  # (N, F)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ax * ey - ay * ex) / den  # along the line of sight, 1 at the point
            u = (ax * dy[:, None] - ay * dx[:, None]) / den  # along the face
        hit = (t > 1e-9) & (t < 1.0 - 1e-7) & (u >= -1e-9) & (u <= 1.0 + 1e-9)
        hidden |= hit.any(axis=1)
    for cx, cy, r in plan.pillars:
        ox, oy = px - cx, py - cy
        dd = dx * dx + dy * dy
        b = (dx * ox + dy * oy) / dd
        disc = b * b - (ox * ox + oy * oy - r * r) / dd
        t = -b - np.sqrt(np.maximum(disc, 0.0))
        hidden |= (disc > 0) & (t > 0) & (t < 1.0 - 1e-7)
    return hidden


def path_summary(plan: FloorPlan, via, step_m: float = 0.02, turn_deg: float = 30.0) -> dict:
    """What a polyline through ``via`` ((M, 2) metres) does in the plan: length_m; turns,
    the via points where the heading changes by more than ``turn_deg``; doors, how many
    times it passes through a doorway; rooms, the names of the rooms it visits in order
    (each change once); min_clearance_m and nearest, its least clearance (sampled every
    ``step_m``) and to what."""
    v = np.asarray(via, dtype=np.float64).reshape(-1, 2)
    seg = np.diff(v, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    dh = np.abs(np.angle(np.exp(1j * np.diff(heading))))
    pts = [v[:1]]
    for a, d, L in zip(v[:-1], seg, lengths):
        n = max(1, int(math.ceil(L / step_m)))
        pts.append(a + d * (np.arange(1, n + 1) / n)[:, None])
    samples = np.concatenate(pts)
    d, what = clearance(plan, samples)
    k = int(np.argmin(d))
    crossings = 0
    for a, e in zip(v[:-1], seg):
        for x0, y0, x1, y1 in plan.doors:
            g = np.array([x1 - x0, y1 - y0])
            den = e[0] * g[1] - e[1] * g[0]
            if den == 0:
                continue
            w = np.array([x0, y0]) - a
            t = (w[0] * g[1] - w[1] * g[0]) / den
            u = (w[0] * e[1] - w[1] * e[0]) / den
            crossings += int(0 <= t <= 1 and 0 <= u <= 1)
    rooms: list[str] = []
    for x, y in samples:
        r = plan.room_at(x, y)
        if r is not None and (not rooms or rooms[-1] != r.name):
            rooms.append(r.name)
    return {
        "length_m": float(lengths.sum()),
        "turns": int((np.degrees(dh) > turn_deg).sum()),
        "doors": crossings,
        "rooms": rooms,
        "min_clearance_m": float(d[k]),
        "nearest": what[k],
        "nearest_at": (float(samples[k, 0]), float(samples[k, 1])),
    }
