"""Paper-style figures (Fig. 3, 4, 7, 8) from plain arrays. Application layer: uses matplotlib.

Every function takes numpy arrays and writes one PNG; nothing here knows about the simulator,
so recorded sessions can be plotted the same way.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .biconic import biconic_polyline, epipole_pixels  # noqa: E402
from .camera import Camera  # noqa: E402
from .control.types import Phase  # noqa: E402

#: the colour of each phase, by name, in run order (the trajectory's legend order): every
#: phase of control.types.PHASES has one (tests/test_controller_machine.py checks); a name
#: that is no phase (a pose before the first state, "?") is shaded grey
PHASE_COLOURS: dict[str, str] = {
    Phase.ALIGN.value: "tab:purple",
    Phase.ROTATE.value: "tab:orange",
    Phase.DISAMBIGUATE.value: "tab:red",
    Phase.TRANSLATE.value: "tab:blue",
    Phase.DONE.value: "tab:green",
    Phase.STALLED.value: "tab:olive",
    Phase.FAILED.value: "black",
}


def _shade_phases(ax, t: np.ndarray, phase: np.ndarray) -> None:
    if len(t) == 0:
        return
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or phase[i] != phase[start]:
            end = t[i] if i < len(t) else t[-1]
            ax.axvspan(
                t[start], end, color=PHASE_COLOURS.get(str(phase[start]), "grey"), alpha=0.08, lw=0
            )
            start = i


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_xi_vs_heading(
    heading_deg: np.ndarray, xi: np.ndarray, path: Path, title: str = "xi against heading (Fig. 3)"
) -> Path:
    """xi against the robot heading at a fixed position: linear (as the paper) and log."""
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 6.0), sharex=True)
    axs[0].plot(heading_deg, xi, lw=1.5)
    axs[1].semilogy(heading_deg, np.maximum(xi, 1e-300), lw=1.5)
    axs[0].set_ylabel("xi = sigma3^2 / sigma2")
    axs[1].set_ylabel("xi (log)")
    axs[1].set_xlabel("heading theta - theta_goal [deg]")
    for ax in axs:
        ax.set_xlim(-180, 180)
        ax.set_xticks(range(-180, 181, 45))
        ax.grid(True, which="both", alpha=0.3)
    axs[0].set_title(title)
    return _save(fig, path)


def plot_trajectory(
    x, y, theta, phase, goal, path: Path, points_xy=None, title: str = "trajectory"
) -> Path:
    """Top view: the path coloured by phase, heading arrows, start and goal."""
    fig, ax = plt.subplots(figsize=(6.5, 6.0))
    if points_xy is not None and len(points_xy):
        ax.scatter(points_xy[:, 0], points_xy[:, 1], s=3, c="0.7", label="scene points")
    for name, col in PHASE_COLOURS.items():
        sel = phase == name
        if np.any(sel):
            ax.plot(x[sel], y[sel], ".", ms=2, color=col, label=name)
    k = max(1, len(x) // 25)
    ax.quiver(
        x[::k],
        y[::k],
        np.cos(theta[::k]),
        np.sin(theta[::k]),
        angles="xy",
        scale=25,
        width=0.003,
        color="0.3",
    )
    ax.plot(x[0], y[0], "o", color="tab:red", ms=8, label="start")
    ax.plot(goal[0], goal[1], "*", color="tab:green", ms=14, label="goal")
    ax.set_aspect("equal")
    pad = 1.0
    ax.set_xlim(min(x.min(), goal[0]) - pad, max(x.max(), goal[0]) + pad)
    ax.set_ylim(min(y.min(), goal[1]) - pad, max(y.max(), goal[1]) + pad)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def plot_rotation(t, omega, xi, heading_deg, phase, path: Path) -> Path:
    """First step (Fig. 7): omega(t), xi(t), heading(t)."""
    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axs[0].plot(t, omega)
    axs[0].set_ylabel("omega [rad/s]")
    axs[1].semilogy(t, np.maximum(xi, 1e-300))
    axs[1].set_ylabel("xi")
    axs[2].plot(t, heading_deg)
    axs[2].set_ylabel("heading error [deg]")
    axs[2].set_xlabel("t [s]")
    for ax in axs:
        _shade_phases(ax, t, phase)
        ax.grid(True, alpha=0.3)
    axs[0].set_title("rotation: omega, xi, heading (Fig. 7); shading = phase")
    return _save(fig, path)


def plot_translation(t, vx, vy, s, distance, phase, path: Path) -> Path:
    """Second step (Fig. 8): v(t), s(t), distance to goal."""
    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axs[0].plot(t, vx, label="vx")
    axs[0].plot(t, vy, label="vy")
    axs[0].set_ylabel("v [m/s] (robot frame)")
    axs[0].legend(fontsize=8)
    axs[1].semilogy(t, np.where(np.isfinite(s) & (s > 0), s, np.nan))
    axs[1].set_ylabel("s(t) [px] (summed)")
    if distance is not None:
        axs[2].semilogy(t, np.maximum(distance, 1e-6))
        axs[2].set_ylabel("distance to goal [m]")
    axs[2].set_xlabel("t [s]")
    for ax in axs:
        _shade_phases(ax, t, phase)
        ax.grid(True, alpha=0.3, which="both")
    axs[0].set_title("translation: v, s, distance (Fig. 8); shading = phase")
    return _save(fig, path)


def plot_latency(lat: dict, path: Path) -> Path:
    """Per-frame latency from a recording (see ``report.frame_latencies``): the two stages
    stacked over time, split into each service's reported compute and the rest (transport,
    decoding, queueing); and the distribution of image -> command."""
    fig, axs = plt.subplots(2, 1, figsize=(7, 6.5))
    t = lat["t"]
    tc = np.nan_to_num(lat["tracker_compute_ms"])
    cc = np.nan_to_num(lat["controller_compute_ms"])
    layers = [
        tc,
        np.maximum(lat["tracker_ms"] - tc, 0),
        cc,
        np.maximum(lat["controller_ms"] - cc, 0),
    ]
    labels = [
        "tracker step",
        "image -> tracker -> matches, rest",
        "controller step",
        "matches -> controller -> command, rest",
    ]
    axs[0].stackplot(
        t,
        *layers,
        labels=labels,
        colors=["tab:blue", "lightsteelblue", "tab:orange", "navajowhite"],
    )
    axs[0].set_xlabel("t [s] (recorder clock, from the first frame)")
    axs[0].set_ylabel("latency [ms]")
    axs[0].legend(fontsize=7, loc="upper right")
    axs[0].set_ylim(0, max(1.0, float(np.percentile(lat["total_ms"], 99)) * 1.2))
    axs[0].grid(True, alpha=0.3)
    total = lat["total_ms"]
    top = max(1.0, float(np.percentile(total, 99)) * 1.5)
    beyond = int(np.sum(total > top))
    axs[1].hist(np.minimum(total, top), bins=60, range=(0, top), color="tab:grey")
    if beyond:
        axs[1].text(
            0.98,
            0.5,
            f"{beyond} frame(s) above {top:.0f} ms (max "
            f"{float(total.max()):.0f} ms) in the last bin",
            transform=axs[1].transAxes,
            ha="right",
            fontsize=8,
        )
    for q, ls in ((50, "-"), (99, "--")):
        v = float(np.percentile(total, q))
        axs[1].axvline(v, color="black", ls=ls, lw=1, label=f"p{q} {v:.1f} ms")
    axs[1].set_xlabel("image -> command [ms]")
    axs[1].set_ylabel("frames")
    axs[1].legend(fontsize=8)
    axs[0].set_title(f"per-frame latency, {len(total)} frames")
    return _save(fig, path)


def plot_image_features(
    camera: Camera,
    desired_px: np.ndarray,
    tracks: list[np.ndarray],
    path: Path,
    l=None,
    n_biconics: int = 12,
    image: np.ndarray | None = None,
    title: str = "features in the image (Fig. 4, 8)",
) -> Path:
    """The panoramic image plane: desired features (circles), current features over time
    (crosses, first to last array), bi-conics of a few pairs of the first array and the
    epipoles of the common line ``l`` if given. tracks: list of (N, 2) pixel arrays, rows
    matching desired_px.
    """
    fig, ax = plt.subplots(figsize=(7, 7))
    if image is not None:
        ax.imshow(image, cmap="gray", origin="upper")
    ang = np.linspace(0, 2 * np.pi, 361)
    r = camera.rim_px if np.isfinite(camera.rim_px) else 0.5 * min(camera.width, camera.height)
    ax.plot(camera.cx + r * np.cos(ang), camera.cy + r * np.sin(ang), "k-", lw=0.8)
    if tracks:
        stack = np.stack(tracks)  # (T, N, 2)
        for j in range(stack.shape[1]):
            ax.plot(stack[:, j, 0], stack[:, j, 1], "-", color="tab:blue", lw=0.4, alpha=0.5)
        ax.plot(stack[0, :, 0], stack[0, :, 1], "x", color="tab:red", ms=4, label="start")
        ax.plot(stack[-1, :, 0], stack[-1, :, 1], "+", color="tab:blue", ms=5, label="end")
        first = stack[0]
        ok = np.flatnonzero(np.isfinite(first[:, 0]) & np.isfinite(desired_px[:, 0]))
        if len(ok):
            pick = ok[np.linspace(0, len(ok) - 1, min(n_biconics, len(ok))).astype(int)]
            xd = camera.back_project(desired_px[pick])
            xa = camera.back_project(first[pick])
            for a_, b_ in zip(xd, xa):
                if (
                    np.all(np.isfinite(a_))
                    and np.all(np.isfinite(b_))
                    and np.linalg.norm(np.cross(a_, b_)) > 0
                ):
                    pl = biconic_polyline(camera, a_, b_)
                    ax.plot(pl[:, 0], pl[:, 1], "-", color="tab:orange", lw=0.7, alpha=0.8)
    ax.plot(
        desired_px[:, 0],
        desired_px[:, 1],
        "o",
        mfc="none",
        color="tab:green",
        ms=5,
        label="desired",
    )
    if l is not None and np.all(np.isfinite(l)):
        e = epipole_pixels(camera, l)
        ax.plot(e[:, 0], e[:, 1], "D", color="magenta", ms=8, label="epipoles")
    ax.set_xlim(0, camera.width)
    ax.set_ylim(camera.height, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title + "; orange: bi-conics")
    return _save(fig, path)


def plot_calibration(camera: Camera, path: Path, image: np.ndarray | None = None) -> Path:
    """The image area of ``camera`` (rim, dead zone, hidden sectors shaded) with the horizon
    and elevation rings every 15 degrees, over ``image`` (H, W[, 3]) when given."""
    from .camera.view import elevation_ring

    W, H = int(camera.width), int(camera.height)
    fig, ax = plt.subplots(figsize=(7, 7 * H / W))
    if image is not None:
        ax.imshow(image if image.ndim == 2 else image[..., ::-1], cmap="gray", vmin=0, vmax=255)
    mask = camera.mask_image()
    shade = np.zeros((H, W, 4))
    shade[mask == 0] = (0.6, 0.0, 0.0, 0.35)  # what does not see the scene
    ax.imshow(shade)
    for el in range(-75, 90, 15):
        m = elevation_ring(camera, np.radians(el))
        if np.isfinite(m).any():
            ax.plot(
                m[:, 0],
                m[:, 1],
                lw=2.0 if el == 0 else 0.8,
                color="tab:orange" if el == 0 else "tab:cyan",
            )
            k = np.nanargmin(np.where(np.isfinite(m[:, 1]), m[:, 1], np.inf))
            if np.isfinite(m[k]).all():
                ax.annotate(
                    f"{el:+d} deg" if el else "horizon",
                    m[k],
                    color="white",
                    fontsize=7,
                    ha="center",
                    va="bottom",
                )
    ax.plot([camera.cx], [camera.cy], "+", color="red")
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_title(f"{camera.model} camera {W} x {H}: rings every 15 deg of elevation")
    return _save(fig, path)
