"""In-process closed loop: ideal camera -> controller -> holonomic kinematics (paper Sec. V)."""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from episervo.camera import Camera
from episervo.control import EpipolarController, Phase, Twist, phase_durations
from episervo.errors import ConfigError, EpiservoError
from episervo.frames import integrate_body_twist, wrap_angle
from episervo.params import flat_values
from episervo.selfcal.refiner import selfcal_metrics

from .calibration_error import calibration_truth, perturb_calibration
from .features import make_features
from .floorplan import clearance
from .mount import mount_for
from .scenario import Scenario, controller_config_for
from .world import floor_plan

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


@dataclass(kw_only=True)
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
    true time since the last frame it processed, as stamps would tell it. The base is a disc
    of ``robot_radius_m``: a step that takes it into a wall, box, pillar or the outer wall
    ends the run at the contact, verdict COLLIDED (a start inside one is a ConfigError).
    """
    t0 = time.perf_counter()
    return drive_loop(ClosedLoop(scenario, progress, snapshot_every), t0)


def drive_loop(loop: "ClosedLoop", t0: float) -> RunResult:
    """Run ``loop`` (a :class:`ClosedLoop`, or one that also writes what it sees) frame by
    frame until it ends or its scenario's max_time_s, losing frames at the run's ``drop``
    rate; its result, wall time from ``t0`` (perf_counter)."""
    run = loop.scenario.run
    while loop.t < run.max_time_s:
        dropped = loop.processed > 0 and run.drop > 0 and loop.cond.random() < run.drop
        if not dropped and loop.frame():
            break
        if loop.drive(dropped):
            break
    return loop.result(t0)


class ClosedLoop:
    """One run's closed loop: the world's features, the controller, the base's commands in
    flight, the clock, and what is recorded (rows, snapshots, phase changes, keyframes).

    Time t and since (the time since the controller's last processed frame) in seconds;
    pose (x m, y m, theta rad) in the world frame; ``pending``: the commands sent and not
    yet applied, None for a frame dropped (``delay_frames`` of them)."""

    def __init__(
        self, scenario: Scenario, progress: Callable[[str], None] | None, snapshot_every: int
    ):
        self.scenario, self.progress, self.snapshot_every = scenario, progress, snapshot_every
        run = scenario.run
        self.cam = scenario.camera.build(scenario.base_dir)
        self.plan = floor_plan(scenario.world)
        self.collided: str | None = None
        self._check_start(scenario.start)
        rng = np.random.default_rng(run.seed)
        self.eye = make_features(scenario, self.cam, rng)
        self.ctrl_cam = perturb_calibration(
            self.cam, run.calib_error_pct, np.random.default_rng(run.seed + 7)
        )
        self.ctrl = EpipolarController(self.ctrl_cam, controller_config_for(scenario))
        self.cond = np.random.default_rng(run.seed + 11)  # jitter and drops: their own stream
        self.dt = 1.0 / run.rate_hz
        self.md_all = self.eye.desired_px
        self.pose = tuple(float(c) for c in scenario.start)
        self.rows: list[tuple] = []
        self.snaps: list[tuple[float, np.ndarray]] = []
        self.keyframes: list[dict] = []
        self.last_phase = self.ctrl.phase.value
        self.changes = [(0.0, self.last_phase, self.ctrl.state.reason)]
        self.last_print = 0.0
        self.t = 0.0
        self.since = self.dt  # time since the controller's last processed frame
        self.cmd = self.applied = Twist()
        self.pending: deque[Twist | None] = deque([None] * run.delay_frames)
        self.t_cmd = 0.0  # when the base last received a command
        self.stopped_by: str | None = None
        self.ma_all = np.full_like(self.md_all, np.nan)
        self.processed = 0

    def _selfcal(self, ctrl: EpipolarController) -> dict:
        """metrics.json's ``selfcal``: the camera the online calibration ended with, how
        sure, what it did, and (a simulation knows it) how far the belief was from the truth
        before and after, on the desired image's scene points."""
        s = ctrl.state.selfcal
        assert s is not None
        notes = {"centre_note": s.centre_note, "shape_note": s.shape_note}
        px = self.md_all
        truth = {
            "given": calibration_truth(self.cam, self.ctrl_cam, px),
            "refined": calibration_truth(self.cam, ctrl.camera, px),
        }
        return selfcal_metrics(s.wire_fields(), {**notes, "truth": truth})

    def _check_start(self, start) -> None:
        """A ConfigError if the start position is inside an obstacle (or the outer wall)."""
        d, what = clearance(self.plan, np.array([start[:2]], dtype=float))
        if d[0] <= 0.05:
            raise ConfigError(
                f"start pose ({start[0]:.3f}, {start[1]:.3f}) is inside the {what[0]}",
                key="start.pose",
            )

    def _contact(self, pose, a: Twist, step: float) -> tuple[tuple, float] | None:
        """Where a step of ``step`` seconds at twist ``a`` from ``pose`` first touches an
        obstacle with the base's disc, as (the pose there, the time taken), or None: the
        clearance is checked at the step's end, and the contact found by bisection (a
        step that moves away from an obstacle it touches is no collision)."""
        r = self.scenario.run.robot_radius_m
        end = integrate_body_twist(pose, a.vx, a.vy, a.omega, step)
        d = clearance(self.plan, np.array([pose[:2], end[:2]], dtype=float))[0]
        if not (d[1] < r and d[1] < d[0]):
            return None
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            p = integrate_body_twist(pose, a.vx, a.vy, a.omega, mid * step)
            if clearance(self.plan, np.array([p[:2]], dtype=float))[0][0] < r:
                hi = mid
            else:
                lo = mid
        return integrate_body_twist(pose, a.vx, a.vy, a.omega, lo * step), lo * step

    def frame(self) -> bool:
        """One frame the tracker and controller see: observe, control, record. True when
        the run ends with it (the simulation stopped, or the controller ended)."""
        try:
            self.ma_all = self.eye.observe(self.pose)
        except EpiservoError as exc:  # e.g. the robot drove into a pillar
            self.stopped_by = f"simulation stopped: {exc}"
            return True
        md_all, ma_all = self.md_all, self.ma_all
        seen = np.isfinite(md_all[:, 0]) & np.isfinite(ma_all[:, 0])
        self.cmd = self.ctrl.step(md_all[seen], ma_all[seen], self.since, ids=np.flatnonzero(seen))
        self.since = 0.0
        st = self.ctrl.state
        self._record(st)
        self.processed += 1
        self._report(st)
        return bool(st.phase.terminal)

    def _record(self, st) -> None:
        """The frame's row, phase change, keyframes and snapshot."""
        t, cmd, pose = self.t, self.cmd, self.pose
        if self.processed == 0:
            self.keyframes.append(_keyframe("start", t, self.eye, self.ma_all, st))
        if st.phase.value != self.last_phase:
            self.last_phase = st.phase.value
            self.changes.append((t, self.last_phase, st.entered_because))
            if self.last_phase == Phase.DISAMBIGUATE.value and not any(
                f["label"] == "aligned" for f in self.keyframes
            ):
                self.keyframes.append(_keyframe("aligned", t, self.eye, self.ma_all, st))
        x, y, theta = pose
        self.rows.append(
            (
                t,
                x,
                y,
                theta,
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
        if self.processed % self.snapshot_every == 0:
            self.snaps.append((t, self.ma_all.copy()))

    def _report(self, st) -> None:
        """The progress line, at most every 0.5 s of wall time, and at the end."""
        if self.progress is None:
            return
        if time.perf_counter() - self.last_print > 0.5 or st.phase.terminal:
            self.last_print = time.perf_counter()
            pose, goal = self.pose, self.scenario.goal
            d = math.hypot(pose[0] - goal[0], pose[1] - goal[1])
            self.progress(
                f"t={self.t:6.2f}s {st.phase.value:<12} dist={d:7.3f} m "
                f"heading={math.degrees(wrap_angle(pose[2] - goal[2])):+8.3f}"
                f" deg xi={st.xi:.2e} pairs={st.n_pairs}"
            )

    def drive(self, dropped: bool) -> bool:
        """The base until the next frame: the command due now (``delay_frames`` late), the
        deadman, one jittered frame interval of motion. True when the base collided (it
        stops at the contact)."""
        run = self.scenario.run
        self.pending.append(None if dropped else self.cmd)
        arrived = self.pending.popleft()
        if arrived is not None:
            self.applied, self.t_cmd = arrived, self.t
        elif self.t - self.t_cmd > run.deadman_s:
            self.applied = Twist()
        dt, jitter = self.dt, run.dt_jitter
        step = dt if jitter == 0 else dt * (1.0 + self.cond.uniform(-jitter, jitter))
        a = self.applied
        hit = self._contact(self.pose, a, step)
        if hit is not None:
            self.pose, step = hit
            self.t += step
            x, y = self.pose[0], self.pose[1]
            what = clearance(self.plan, np.array([[x, y]]))[1][0]
            self.collided = f"collided with the {what} at ({x:.3f}, {y:.3f}) m, t = {self.t:.2f} s"
            return True
        self.pose = integrate_body_twist(self.pose, a.vx, a.vy, a.omega, step)
        self.t += step
        self.since += step
        return False

    def result(self, t0: float) -> RunResult:
        """The end: the commands still in flight executed, metrics, the RunResult. t0: the
        run's start, perf_counter seconds (for its wall time)."""
        # the base still executes what it was sent before the end (actuation delay)
        for late in self.pending if self.collided is None else ():
            if late is None:
                continue
            if self._contact(self.pose, late, self.dt) is not None:
                break  # the base stops short of an obstacle rather than run into it
            self.pose = integrate_body_twist(self.pose, late.vx, late.vy, late.omega, self.dt)
            self.t += self.dt
        if self.stopped_by is None:
            self.snaps.append((self.t, self.ma_all.copy()))
        sc, ctrl, eye = self.scenario, self.ctrl, self.eye
        wall = time.perf_counter() - t0
        metrics = summarise(sc, ctrl, self.pose, self.rows, self.changes, self.t, wall)
        if self.stopped_by is not None:
            failed = Phase.FAILED.value
            metrics.update(verdict=failed, final_phase=failed, reason=self.stopped_by)
            metrics["false_done"] = False
        metrics["collisions"] = int(self.collided is not None)
        if self.collided is not None:
            metrics.update(verdict="COLLIDED", reason=self.collided, false_done=False)
        metrics["features"] = eye.kind
        if ctrl.state.selfcal is not None:
            metrics["selfcal"] = self._selfcal(ctrl)
        # what the run ran with, by node, as a launch's nodes state it (docs/parameters.md)
        metrics["params"] = {"controller": flat_values(ctrl.config)}
        if eye.kind == "rendered":
            metrics["tracker_status_frames"] = dict(eye.status_counts)
            metrics["params"]["tracker"] = flat_values(eye.tracker.config)
            if eye.tracker.leveller is not None:
                metrics["tracker_level"] = level_metrics(eye.tracker.leveller, sc.run)
        return RunResult(
            scenario=sc,
            rows=self.rows,
            metrics=metrics,
            desired_px=self.md_all,
            snapshots=self.snaps,
            camera=self.cam,
            controller_camera=self.ctrl_cam,
            points_world=eye.points_world,
            phase_changes=self.changes,
            features=eye,
            keyframes=self.keyframes,
        )


def level_metrics(leveller, run) -> dict:
    """metrics.json's ``tracker_level``: the head's lean the tracker measured
    (:class:`~episervo.tracking.levelling.LevelEstimate`) and, against the simulated mount,
    the angle between the rotation it uses and the truth (``error_deg``; the mirror's own
    axis when none is applied)."""
    out = dataclasses.asdict(leveller.estimate)
    mount = mount_for(run.mount_tilt_deg, run.mount_offset_mm, run.seed)
    true = np.eye(3) if mount is None else mount.R_robot_sensor
    used = np.eye(3) if leveller.R_robot_mirror is None else leveller.R_robot_mirror
    z = np.array([0.0, 0.0, 1.0])  # the vertical each puts the mirror's axis at
    cos = float(np.clip((true @ z) @ (used @ z), -1.0, 1.0))
    out["truth_tilt_deg"] = float(np.degrees(np.arccos(np.clip(true[2, 2], -1.0, 1.0))))
    out["error_deg"] = float(np.degrees(np.arccos(cos)))
    return out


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
        "false_done": verdict == Phase.DONE.value and not converged,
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
        "mount_tilt_deg": run.mount_tilt_deg,
        "mount_offset_mm": run.mount_offset_mm,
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
