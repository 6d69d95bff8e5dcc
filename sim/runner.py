"""In-process closed loop: ideal camera -> controller -> holonomic kinematics (paper Sec. V)."""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from episervo.camera import Camera
from episervo.control import EpipolarController, Twist, phase_durations
from episervo.errors import EpiservoError
from episervo.frames import integrate_body_twist, wrap_angle
from episervo.params import flat_values

from .calibration_error import perturb_calibration
from .features import make_features
from .scenario import Scenario, controller_config_for

TIMESERIES_COLUMNS = (
    "t",
    "x",
    "y",
    "theta",
    "xi",
    "s",
    "s_mean",
    "omega",
    "vx",
    "vy",
    "phase",
    "n_pairs",
)


@dataclass
class RunResult:
    """What one simulated run produced.

    rows: one tuple per step, columns TIMESERIES_COLUMNS (t s, pose m/rad, xi, s px, command
    m/s and rad/s, phase name, usable pairs). metrics: the summary (see :func:`summarise`).
    snapshots: (t, (N, 2) current pixels) every ``snapshot_every`` steps, for figures.
    desired_px: (N, 2) the desired image's features. camera: true calibration;
    controller_camera: what the controller was given.
    """

    scenario: Scenario
    rows: list[tuple]
    metrics: dict
    desired_px: np.ndarray
    snapshots: list[tuple[float, np.ndarray]]
    camera: Camera
    controller_camera: Camera
    points_world: np.ndarray
    phase_changes: list[tuple[float, str, str]] = field(default_factory=list)
    features: object = None
    keyframes: list[dict] = field(default_factory=list)

    def column(self, name: str) -> np.ndarray:
        i = TIMESERIES_COLUMNS.index(name)
        if name == "phase":
            return np.array([r[i] for r in self.rows])
        return np.array([r[i] for r in self.rows], dtype=np.float64)


def run_scenario(
    scenario: Scenario, *, progress: Callable[[str], None] | None = None, snapshot_every: int = 15
) -> RunResult:
    """Run the closed loop until the controller ends (DONE, STALLED or FAILED) or max_time_s.

    The run's conditions (``scenario.run``): camera frames every 1 / rate_hz seconds, each
    interval jittered uniformly by +/- dt_jitter of it; each frame after the first lost with
    probability ``drop`` before the tracker and controller see it (the base keeps its last
    command, and stops after ``deadman_s`` without one, as a real base does); each command
    applied ``delay_frames`` frames after the frame it answers. The controller is told the
    true time since the last frame it processed, as stamps would tell it.
    """
    t0 = time.perf_counter()
    run = scenario.run
    cam = scenario.camera.build(scenario.base_dir)
    rng = np.random.default_rng(run.seed)
    eye = make_features(scenario, cam, rng)
    ctrl_cam = perturb_calibration(cam, run.calib_error_pct, np.random.default_rng(run.seed + 7))
    ctrl = EpipolarController(ctrl_cam, controller_config_for(scenario))
    cond = np.random.default_rng(run.seed + 11)  # jitter and drops: their own stream
    dt = 1.0 / run.rate_hz
    md_all = eye.desired_px
    pose = tuple(float(c) for c in scenario.start)
    rows, snaps, changes, keyframes = [], [], [], []
    last_phase = ctrl.phase.value
    changes.append((0.0, last_phase, ctrl.state.reason))
    last_print = 0.0
    t = 0.0
    since = dt  # time since the controller's last processed frame
    cmd = applied = Twist()
    pending: deque[Twist | None] = deque([None] * run.delay_frames)
    t_cmd = 0.0  # when the base last received a command
    stopped_by = None
    ma_all = np.full_like(md_all, np.nan)
    processed = 0
    while t < run.max_time_s:
        dropped = processed > 0 and run.drop > 0 and cond.random() < run.drop
        if not dropped:
            try:
                ma_all = eye.observe(pose)
            except EpiservoError as exc:  # e.g. the robot drove into a pillar
                stopped_by = f"simulation stopped: {exc}"
                break
            seen = np.isfinite(md_all[:, 0]) & np.isfinite(ma_all[:, 0])
            cmd = ctrl.step(md_all[seen], ma_all[seen], since, ids=np.flatnonzero(seen))
            since = 0.0
            st = ctrl.state
            if processed == 0:
                keyframes.append(_keyframe("start", t, eye, ma_all, st))
            if st.phase.value != last_phase:
                last_phase = st.phase.value
                changes.append((t, last_phase, st.entered_because))
                if last_phase == "DISAMBIGUATE" and not any(
                    f["label"] == "aligned" for f in keyframes
                ):
                    keyframes.append(_keyframe("aligned", t, eye, ma_all, st))
            rows.append(
                (
                    t,
                    pose[0],
                    pose[1],
                    pose[2],
                    st.xi,
                    st.s,
                    st.s_mean,
                    cmd.omega,
                    cmd.vx,
                    cmd.vy,
                    st.phase.value,
                    st.n_pairs,
                )
            )
            if processed % snapshot_every == 0:
                snaps.append((t, ma_all.copy()))
            processed += 1
            if progress is not None and (
                time.perf_counter() - last_print > 0.5 or st.phase.terminal
            ):
                last_print = time.perf_counter()
                d = math.hypot(pose[0] - scenario.goal[0], pose[1] - scenario.goal[1])
                progress(
                    f"t={t:6.2f}s {st.phase.value:<12} dist={d:7.3f} m "
                    f"heading={math.degrees(wrap_angle(pose[2] - scenario.goal[2])):+8.3f}"
                    f" deg xi={st.xi:.2e} pairs={st.n_pairs}"
                )
            if st.phase.terminal:
                break
        pending.append(None if dropped else cmd)
        arrived = pending.popleft()
        if arrived is not None:
            applied, t_cmd = arrived, t
        elif t - t_cmd > run.deadman_s:
            applied = Twist()
        step = (
            dt if run.dt_jitter == 0 else dt * (1.0 + cond.uniform(-run.dt_jitter, run.dt_jitter))
        )
        pose = integrate_body_twist(pose, applied.vx, applied.vy, applied.omega, step)
        t += step
        since += step
    # the base still executes what it was sent before the end (actuation delay)
    for late in pending:
        if late is None:
            continue
        pose = integrate_body_twist(pose, late.vx, late.vy, late.omega, dt)
        t += dt
    if stopped_by is None:
        snaps.append((t, ma_all.copy()))
    metrics = summarise(scenario, ctrl, pose, rows, changes, t, time.perf_counter() - t0)
    if stopped_by is not None:
        metrics.update(verdict="FAILED", final_phase="FAILED", reason=stopped_by)
        metrics["false_done"] = False
    metrics["features"] = eye.kind
    # what the run ran with, by node, as a launch's nodes state it (docs/parameters.md)
    metrics["params"] = {"controller": flat_values(ctrl.config)}
    if eye.kind == "rendered":
        metrics["tracker_status_frames"] = dict(eye.status_counts)
        metrics["params"]["tracker"] = flat_values(eye.tracker.config)
    return RunResult(
        scenario,
        rows,
        metrics,
        md_all,
        snaps,
        cam,
        ctrl_cam,
        eye.points_world,
        changes,
        features=eye,
        keyframes=keyframes,
    )


def _keyframe(label: str, t: float, eye, current_all: np.ndarray, st) -> dict:
    """What the paper's Fig. 4 shows at one moment: the image (rendered mode), the current
    features and the common line l."""
    return {
        "label": label,
        "t": t,
        "image": eye.last_image,
        "current_px": current_all.copy(),
        "l": np.array(st.l, dtype=float),
    }


def summarise(
    scenario: Scenario, ctrl: EpipolarController, pose, rows, changes, t_end: float, wall: float
) -> dict:
    """metrics.json content: the controller's verdict next to the ground truth.

    verdict: the controller's final phase (DONE, STALLED or FAILED), or TIMEOUT when max_time_s
    ran out first. converged: the ground-truth error is within the run's tolerance
    (tol_position_m and tol_heading_deg, given next to it), whatever the controller said.
    false_done: DONE but not converged. distance_estimate_m: the controller's own estimate.
    """
    run = scenario.run
    phases = phase_durations(changes, t_end)
    st = ctrl.state
    err = pose_errors(scenario.goal, pose)
    converged = (
        err["position_error_m"] <= run.tol_position_m
        and abs(err["heading_error_deg"]) <= run.tol_heading_deg
    )
    verdict = st.phase.value if st.phase.terminal else "TIMEOUT"
    a = st.arrival
    return {
        "scenario": scenario.name,
        "controller": run.controller,
        "verdict": verdict,
        "converged": converged,
        "false_done": verdict == "DONE" and not converged,
        "tolerance": {"position_m": run.tol_position_m, "heading_deg": run.tol_heading_deg},
        "final_phase": st.phase.value,
        "reason": st.reason,
        **err,
        "distance_estimate_m": None if a is None else float(a.distance_m),
        "noise_estimate_px": None if a is None else float(a.noise_px),
        "final_pose": [pose[0], pose[1], pose[2]],
        "start_pose": list(scenario.start),
        "goal_pose": list(scenario.goal),
        "start_distance_m": math.hypot(
            scenario.start[0] - scenario.goal[0], scenario.start[1] - scenario.goal[1]
        ),
        "steps": len(rows),
        "sim_time_s": t_end,
        "wall_time_s": wall,
        "phases": phases,
        "phase_changes": [{"t": round(t, 6), "phase": p, "reason": r} for t, p, r in changes],
        "noise_px": run.noise_px,
        "calib_error_pct": run.calib_error_pct,
        "seed": run.seed,
        "conditions": {
            "rate_hz": run.rate_hz,
            "dt_jitter": run.dt_jitter,
            "drop": run.drop,
            "delay_frames": run.delay_frames,
        },
    }


def pose_errors(goal, pose) -> dict:
    """Ground-truth error of ``pose`` against ``goal``: position_error_m, heading_error_deg."""
    return {
        "position_error_m": math.hypot(pose[0] - goal[0], pose[1] - goal[1]),
        "heading_error_deg": math.degrees(wrap_angle(pose[2] - goal[2])),
    }
