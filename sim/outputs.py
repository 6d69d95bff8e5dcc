"""Write a simulated run to a folder: metrics.json, timeseries.csv and the paper's figures."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from episervo.biconic import auto_epipolar
from episervo.frames import world_to_mirror, wrap_angle

from .runner import TIMESERIES_COLUMNS, RunResult
from .world import hall_points

CSV_COLUMNS = ("t", "x", "y", "theta", "xi", "s", "omega", "vx", "vy", "phase", "s_mean", "n_pairs")


def xi_against_heading(result: RunResult, steps: int = 361) -> tuple[np.ndarray, np.ndarray]:
    """xi at the start position for headings -180..180 deg (true calibration, the hall's ideal
    wall points whatever the run's feature source)."""
    sc = result.scenario
    cam, h = result.camera, sc.camera.height
    points = hall_points(sc.world)
    xd = cam.to_mirror(world_to_mirror(points, sc.goal, h))
    heads = np.linspace(-180.0, 180.0, steps)
    out = np.full(steps, np.nan)
    for i, hd in enumerate(heads):
        pose = (sc.start[0], sc.start[1], sc.goal[2] + math.radians(hd))
        xa = cam.to_mirror(world_to_mirror(points, pose, h))
        ok = np.isfinite(xd[:, 0]) & np.isfinite(xa[:, 0])
        if ok.sum() >= 3:
            out[i] = auto_epipolar(xd[ok], xa[ok]).xi
    return heads, out


def write_timeseries(result: RunResult, path: Path) -> None:
    idx = [TIMESERIES_COLUMNS.index(c) for c in CSV_COLUMNS]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for r in result.rows:
            w.writerow([r[i] if isinstance(r[i], str) else repr(float(r[i])) for i in idx])


def write_run(result: RunResult, out: Path, figures: bool = True) -> list[Path]:
    """Write metrics.json, timeseries.csv and (optionally) PNG figures; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "metrics.json", out / "timeseries.csv"]
    paths[0].write_text(json.dumps(result.metrics, indent=2, default=float) + "\n")
    write_timeseries(result, paths[1])
    if figures:
        paths += write_figures(result, out)
    return paths


def write_figures(result: RunResult, out: Path) -> list[Path]:
    from episervo import plots

    sc = result.scenario
    t, x, y, th = (result.column(c) for c in ("t", "x", "y", "theta"))
    phase = result.column("phase")
    head = np.degrees(wrap_angle(th - sc.goal[2]))
    dist = np.hypot(x - sc.goal[0], y - sc.goal[1])
    files = []
    hd, xi = xi_against_heading(result)
    files.append(
        plots.plot_xi_vs_heading(
            hd,
            xi,
            out / "fig3_xi_vs_heading.png",
            title=f"xi against heading at the start ({sc.start[0]:g}, {sc.start[1]:g}) m",
        )
    )
    files.append(
        plots.plot_trajectory(
            x,
            y,
            th,
            phase,
            sc.goal,
            out / "trajectory.png",
            title=f"{sc.name}: {result.metrics['final_phase']}, "
            f"error {result.metrics['position_error_m']:.4f} m"
            f" / {result.metrics['heading_error_deg']:+.4f} deg",
        )
    )
    files.append(
        plots.plot_rotation(
            t, result.column("omega"), result.column("xi"), head, phase, out / "fig7_rotation.png"
        )
    )
    files.append(
        plots.plot_translation(
            t,
            result.column("vx"),
            result.column("vy"),
            result.column("s"),
            dist,
            phase,
            out / "fig8_translation.png",
        )
    )
    tracks = [s for _, s in result.snapshots]
    files.append(
        plots.plot_image_features(
            result.camera,
            result.desired_px,
            tracks,
            out / "fig8_feature_motion.png",
            title="feature motion over the run",
        )
    )
    for kf in result.keyframes:
        cur = kf["current_px"]
        seen = np.isfinite(cur[:, 0]) & np.isfinite(result.desired_px[:, 0])
        files.append(
            plots.plot_image_features(
                result.camera,
                result.desired_px[seen],
                [cur[seen]],
                out / f"fig4_{kf['label']}.png",
                l=kf["l"] if kf["label"] == "aligned" else None,
                image=kf["image"],
                title=f"{kf['label']} (t={kf['t']:.1f} s): {int(seen.sum())} pairs",
            )
        )
    return files
