"""Figures of routes on the floor plan: the key poses of a route (``route show``) and repeat
paths over the taught one (``route repeat``, ``route sweep``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def draw_plan(ax, spec) -> None:
    """The world's outer walls, interior walls, boxes and pillars on matplotlib axes ``ax``
    (metres, the world frame)."""
    from matplotlib.patches import Circle, Polygon, Rectangle

    from .world import floor_plan

    hx, hy = spec.half_x, spec.half_y
    ax.add_patch(Rectangle((-hx, -hy), 2 * hx, 2 * hy, fill=False, lw=2.0, color="0.2"))
    plan = floor_plan(spec)
    for s in plan.solids:
        ax.add_patch(Polygon(s.corners(), closed=True, color="0.35", lw=0))
    for x, y, r in plan.pillars:
        ax.add_patch(Circle((x, y), r, color="0.35", lw=0))
    for room in plan.rooms:
        if room.name:
            x0, y0, x1, y1 = room.rect
            ax.text(
                0.5 * (x0 + x1),
                0.5 * (y0 + y1),
                room.name,
                ha="center",
                va="center",
                fontsize=7,
                color="0.55",
            )
    ax.set_xlim(-hx - 0.5, hx + 0.5)
    ax.set_ylim(-hy - 0.5, hy + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _keys_xy(route) -> np.ndarray:
    return np.array([k.pose_truth or k.pose_odom for k in route.keys], dtype=np.float64)


def route_figure(route, spec, out: str | Path, *, taught=None, repeats=(), title="") -> Path:
    """A PNG of ``route``'s key poses (numbered, with their headings) on ``spec``'s floor
    plan; ``taught``: (T, >=2) the teach run's path; ``repeats``: (T, >=2) repeat paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hx, hy = spec.half_x, spec.half_y
    w = 10.0
    fig, ax = plt.subplots(figsize=(w, max(3.0, w * hy / hx)))
    draw_plan(ax, spec)
    if taught is not None:
        ax.plot(taught[:, 0], taught[:, 1], color="tab:blue", lw=1.2, label="taught path")
    for i, p in enumerate(repeats):
        ax.plot(
            p[:, 0],
            p[:, 1],
            color="tab:orange",
            lw=0.7,
            alpha=0.6,
            label="repeats" if i == 0 else None,
        )
    k = _keys_xy(route)
    L = 0.35
    ax.quiver(
        k[:, 0],
        k[:, 1],
        L * np.cos(k[:, 2]),
        L * np.sin(k[:, 2]),
        angles="xy",
        scale_units="xy",
        scale=1,
        color="tab:red",
        width=0.003,
    )
    ax.plot(k[:, 0], k[:, 1], "o", color="tab:red", ms=3, label="key images")
    step = max(1, len(k) // 40)
    for i in range(0, len(k), step):
        ax.annotate(str(i), k[i, :2], fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_title(title or f"route {route.name}: {len(k)} keys, {route.length_m:.1f} m")
    ax.legend(loc="upper right", fontsize=7)
    out = Path(out)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def key_table(route) -> list[str]:
    """One line per key: index, pose, spacing from the previous key, what chose it."""
    lines, prev = [], None
    for i, key in enumerate(route.keys):
        x, y, th = key.pose_odom
        gap = "" if prev is None else f"{math.hypot(x - prev[0], y - prev[1]):5.2f} m"
        lines.append(
            f"{i:4d}  t={key.t_s:7.2f} s  ({x:7.3f}, {y:7.3f}, {math.degrees(th):+7.1f} deg)"
            f"  {gap:>7}  {key.chosen}"
        )
        prev = (x, y)
    return lines
