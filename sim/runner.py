"""In-process closed loop: ideal camera -> controller -> holonomic kinematics (paper Sec. V)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from episervo.camera import HyperbolicCamera
from episervo.control import ControllerConfig, EpipolarController, Phase, Twist
from episervo.errors import EpiservoError
from episervo.frames import integrate_body_twist, wrap_angle

from .calibration_error import perturb_calibration
from .features import make_features
from .scenario import Scenario

TIMESERIES_COLUMNS = ("t", "x", "y", "theta", "xi", "s", "s_mean", "omega", "vx", "vy",
                      "phase", "n_pairs")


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
    camera: HyperbolicCamera
    controller_camera: HyperbolicCamera
    points_world: np.ndarray
    phase_changes: list[tuple[float, str, str]] = field(default_factory=list)
    features: object = None
    keyframes: list[dict] = field(default_factory=list)

    def column(self, name: str) -> np.ndarray:
        i = TIMESERIES_COLUMNS.index(name)
        if name == "phase":
            return np.array([r[i] for r in self.rows])
        return np.array([r[i] for r in self.rows], dtype=np.float64)


def controller_config_for(scenario: Scenario) -> ControllerConfig:
    return ControllerConfig.from_dict(scenario.controller, preset=scenario.run.controller,
                                      source=scenario.source)


def run_scenario(scenario: Scenario, *, progress: Callable[[str], None] | None = None,
                 snapshot_every: int = 15) -> RunResult:
    """Run the closed loop until the controller is DONE or FAILED or max_time_s passes."""
    t0 = time.perf_counter()
    run = scenario.run
    cam = scenario.camera.build(scenario.base_dir)
    rng = np.random.default_rng(run.seed)
    eye = make_features(scenario, cam, rng)
    ctrl_cam = perturb_calibration(cam, run.calib_error_pct, np.random.default_rng(run.seed + 7))
    ctrl = EpipolarController(ctrl_cam, controller_config_for(scenario))
    dt = 1.0 / run.rate_hz
    md_all = eye.desired_px
    pose = tuple(float(c) for c in scenario.start)
    rows, snaps, changes, keyframes = [], [], [], []
    last_phase = ctrl.phase.value
    changes.append((0.0, last_phase, ctrl.state.reason))
    n_steps = int(math.ceil(run.max_time_s / dt))
    last_print = 0.0
    t = 0.0
    cmd = Twist()
    stopped_by = None
    for k in range(n_steps):
        try:
            ma_all = eye.observe(pose)
        except EpiservoError as exc:     # e.g. the robot drove into a pillar
            stopped_by = f"simulation stopped: {exc}"
            break
        seen = np.isfinite(md_all[:, 0]) & np.isfinite(ma_all[:, 0])
        cmd = ctrl.step(md_all[seen], ma_all[seen], dt, ids=np.flatnonzero(seen))
        st = ctrl.state
        if k == 0:
            keyframes.append(_keyframe("start", t, eye, ma_all, st))
        if st.phase.value != last_phase:
            last_phase = st.phase.value
            changes.append((t, last_phase, st.entered_because))
            if last_phase == "DISAMBIGUATE" and not any(f["label"] == "aligned"
                                                         for f in keyframes):
                keyframes.append(_keyframe("aligned", t, eye, ma_all, st))
        rows.append((t, pose[0], pose[1], pose[2], st.xi, st.s, st.s_mean, cmd.omega, cmd.vx,
                     cmd.vy, st.phase.value, st.n_pairs))
        if k % snapshot_every == 0:
            snaps.append((t, ma_all.copy()))
        if progress is not None and (time.perf_counter() - last_print > 0.5 or st.phase.terminal):
            last_print = time.perf_counter()
            d = math.hypot(pose[0] - scenario.goal[0], pose[1] - scenario.goal[1])
            progress(f"t={t:6.2f}s {st.phase.value:<12} dist={d:7.3f} m "
                     f"heading={math.degrees(wrap_angle(pose[2] - scenario.goal[2])):+8.3f} deg "
                     f"xi={st.xi:.2e} pairs={st.n_pairs}")
        if st.phase.terminal:
            break
        pose = integrate_body_twist(pose, cmd.vx, cmd.vy, cmd.omega, dt)
        t += dt
    if stopped_by is None:
        snaps.append((t, ma_all.copy()))
    metrics = summarise(scenario, ctrl, pose, rows, changes, t, time.perf_counter() - t0)
    if stopped_by is not None:
        metrics.update(converged=False, final_phase="FAILED", reason=stopped_by)
    metrics["features"] = eye.kind
    if eye.kind == "rendered":
        metrics["tracker_status_frames"] = dict(eye.status_counts)
    return RunResult(scenario, rows, metrics, md_all, snaps, cam, ctrl_cam, eye.points_world,
                     changes, features=eye, keyframes=keyframes)


def _keyframe(label: str, t: float, eye, current_all: np.ndarray, st) -> dict:
    """What the paper's Fig. 4 shows at one moment: the image (rendered mode), the current
    features and the common line l."""
    return {"label": label, "t": t, "image": eye.last_image, "current_px": current_all.copy(),
            "l": np.array(st.l, dtype=float)}


def summarise(scenario: Scenario, ctrl: EpipolarController, pose, rows, changes, t_end: float,
              wall: float) -> dict:
    """metrics.json content: converged, errors, final pose, timing and phase durations."""
    gx, gy, gth = scenario.goal
    sx, sy, _ = scenario.start
    phases: dict[str, float] = {}
    bounds = [c[0] for c in changes] + [t_end]
    for (t_a, name, _), t_b in zip(changes, bounds[1:]):
        phases[name] = phases.get(name, 0.0) + (t_b - t_a)
    phases = {k: round(v, 6) for k, v in phases.items() if not Phase(k).terminal}
    st = ctrl.state
    return {
        "scenario": scenario.name,
        "controller": scenario.run.controller,
        "converged": st.phase is Phase.DONE,
        "final_phase": st.phase.value,
        "reason": st.reason,
        "position_error_m": math.hypot(pose[0] - gx, pose[1] - gy),
        "heading_error_deg": math.degrees(wrap_angle(pose[2] - gth)),
        "final_pose": [pose[0], pose[1], pose[2]],
        "start_pose": list(scenario.start),
        "goal_pose": list(scenario.goal),
        "start_distance_m": math.hypot(sx - gx, sy - gy),
        "steps": len(rows),
        "sim_time_s": t_end,
        "wall_time_s": wall,
        "phases": phases,
        "phase_changes": [{"t": round(t, 6), "phase": p, "reason": r} for t, p, r in changes],
        "noise_px": scenario.run.noise_px,
        "calib_error_pct": scenario.run.calib_error_pct,
        "seed": scenario.run.seed,
    }
