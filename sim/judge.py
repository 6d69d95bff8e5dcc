"""The judge: a simulation node that compares the controller's verdict with the ground truth
(``sim/pose``) and writes ``metrics.json`` -- the same fields as the in-process runner.

It writes once, at the controller's first terminal phase (then exits), or when stopped
before (verdict TIMEOUT). Times are seconds since the first controller state; start_pose is
the first pose the base published. The final pose is, as in the in-process runner, the one
``delay_frames`` steps after the terminal frame (the commands the base still had to apply;
lockstep), or the newest if it does not come within 2 s (``final_pose_seq`` and
``final_pose_by`` say which); with ``--final-pose rest``, or when the frames are not numbered
by the base's steps (a realtime camera, a ROS 2 robot's: the pose of the terminal frame's seq
does not have its stamp), the first pose after the terminal state at which the robot has
stood still for 0.3 s.

After ``episervo teach`` the goal is where the taught image was taken (:mod:`episervo_sim.taught`),
not the scenario's: ``goal`` says which, ``taught`` how it was found. When that pose cannot
be known (``cannot_judge`` says why), ``converged``, ``false_done`` and the errors are None:
the judge says it cannot judge rather than score the wrong goal.

``--goal X,Y,TH`` judges that pose instead (``goal: "given"``; a teach changes nothing);
``--route FOLDER`` the route's last key's ground truth (``goal: "route"``), and on a route
(a route node's ``route/state``) the run ends at the terminal phase that ends the route
(:class:`episervo.route.progress.RouteWatch`: not a DONE at an intermediate key, nor a loss
the route recovers from) or at the route's own LOST (verdict LOST); metrics then add
``route``, the route node's last state."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

from episervo.control import TERMINAL_PHASE_NAMES, Phase, phase_durations
from episervo.argtypes import pose_arg
from episervo.messages import ControllerStateMsg, ImageMsg, PoseMsg, RouteStateMsg, TeachMsg
from episervo.runtime import Node, node_parser, run_node
from episervo.runtime.files import save_json
from episervo.selfcal.refiner import selfcal_metrics

from episervo.route.progress import RouteWatch

from .runner import pose_errors
from .scenario import Scenario, load_scenario
from .taught import PoseHistory

#: the controller's terminal phases, by name (declared in episervo.control.types)
TERMINAL = TERMINAL_PHASE_NAMES
#: --final-pose rest: the robot stands still when its pose has not changed for this long, s
#: (a pose repeated once is a base publishing faster than its robot's ground truth comes)
REST_S = 0.3


class JudgeNode(Node):
    def __init__(
        self,
        opt,
        stop=None,
        *,
        scenario: Scenario,
        out: Path,
        delay_frames: int = 0,
        final_pose: str = "seq",
        goal: tuple[float, float, float] | None = None,
        goal_kind: str = "given",
    ):
        super().__init__("judge", opt, stop)
        self.delay_frames = delay_frames
        #: "seq": the pose numbered as the terminal frame (+ delay_frames); "rest": the first
        #: pose after the terminal state at which the robot has stood still for REST_S, for
        #: a camera whose frames are not numbered by the base's steps (a ROS 2 robot's)
        self.final_by = final_pose
        self._rest: PoseMsg | None = None
        self._still_since = 0.0  # monotonic s: since when the pose has not changed
        self.poses: dict[int, PoseMsg] = {}  # the last poses by seq
        self.got_final = threading.Event()
        self.t_first_pose: float | None = None  # monotonic s: the loop's first step
        self.t_done: float | None = None  # monotonic s: the terminal state
        self.scenario, self.out = scenario, Path(out)
        self.lock = threading.Lock()
        self.final: ControllerStateMsg | None = None
        self.pose = self.first_pose = None
        self.changes: list[tuple[float, str, str]] = []
        self.done = threading.Event()
        self.t0 = time.monotonic()
        self.history = PoseHistory()
        self.teach_seen = False  # a teach asked for, its desired image not announced yet
        #: after a teach: {"stamp", "pose" (None: not known), "how"}
        self.taught: dict | None = None
        self.goal, self.goal_kind = goal, goal_kind  # given: judged instead of the scenario's
        self.watch = RouteWatch()  # the route node's newest state, if there is one

    def setup(self) -> None:
        self.subscribe(self.keys.state, ControllerStateMsg, self._on_state)
        self.subscribe(self.keys.pose, PoseMsg, self._on_pose)
        self.subscribe(self.keys.teach, TeachMsg, self._on_teach)
        self.subscribe(self.keys.desired, ImageMsg, self._on_desired, max_bytes=ImageMsg.MAX_BYTES)
        self.subscribe(self.keys.route_state, RouteStateMsg, self._on_route)

    def _on_route(self, m: RouteStateMsg) -> None:
        with self.lock:
            if self.watch.on_route(m) and not self.done.is_set() and self.final is not None:
                self._end()  # the route gave up: its loss ends the run

    def _on_teach(self, m: TeachMsg) -> None:
        with self.lock:
            self.teach_seen = True

    def _on_desired(self, m: ImageMsg) -> None:
        """A desired image announced: after a teach (or stamped as a frame of this run),
        the goal becomes the pose it was taken at."""
        run = self.scenario.run
        with self.lock:
            if self.done.is_set() or self.goal is not None:
                return
            if not (self.teach_seen or m.stamp in self.history.by_stamp):
                return  # the one loaded from a file at the tracker's start
            self.teach_seen = False
            pose, how = self.history.frame_pose(m.stamp, run.tol_position_m, run.tol_heading_deg)
            self.taught = {"stamp": m.stamp, "pose": pose, "how": how}

    def _on_state(self, m: ControllerStateMsg) -> None:
        with self.lock:
            if self.done.is_set():
                return
            if not self.changes or self.changes[-1][1] != m.phase:
                self.changes.append((m.stamp, m.phase, m.reason))
            self.final = m
            if self.watch.ends_run(m.phase, m.desired_stamp, m.phase in TERMINAL):
                self._end()

    def _end(self) -> None:
        """The run ended at the last state (under the lock)."""
        self.t_done = time.monotonic()
        self.done.set()
        if self._final_pose() is not None:
            self.got_final.set()

    def _on_pose(self, m: PoseMsg) -> None:
        with self.lock:
            last, now = self.pose, time.monotonic()
            if last is None or (m.x, m.y, m.theta) != (last.x, last.y, last.theta):
                self._still_since = now
            elif self.done.is_set() and self._rest is None and now - self._still_since >= REST_S:
                self._rest = m
            self.pose = m
            if self.first_pose is None:
                self.first_pose, self.t_first_pose = m, time.monotonic()
            self.poses[m.seq] = m
            self.poses.pop(m.seq - 64, None)
            self.history.add(m, time.time())
            if self._final_pose() is not None:
                self.got_final.set()

    def _final_pose(self) -> PoseMsg | None:
        """The pose the run ended at: ``delay_frames`` steps after the terminal frame (under
        the lock)."""
        if self.final is None or self.final.phase not in TERMINAL:
            return None
        if self._final_by() == "rest":
            return self._rest
        return self.poses.get(self.final.seq + self.delay_frames)

    def _final_by(self) -> str:
        """How the final pose is found (under the lock): "seq" only when the base numbers the
        frames (the pose of the terminal frame's seq has the terminal frame's stamp, as in
        lockstep); a realtime camera numbers its own frames, and a pose of the same seq is
        one of another instant (seconds earlier: a false verdict), so then "rest"."""
        if self.final_by == "rest" or self.final is None:
            return "rest"
        p = self.poses.get(self.final.seq)
        return "seq" if p is not None and p.stamp == self.final.stamp else "rest"

    def run(self) -> int:
        while not self.done.wait(0.1) and not self.stop.is_set():
            pass
        if self.done.is_set():
            self.got_final.wait(2.0)
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
        except OSError:
            pass  # save_json says why the file cannot be written
        save_json(self.out, self.metrics())
        return 0

    def metrics(self) -> dict:
        with self.lock:
            st, first, changes = self.final, self.first_pose, list(self.changes)
            found = self._final_pose()
            pose = found or self.pose
            final_by = self._final_by() if found is not None else "newest"
            taught = dict(self.taught) if self.taught else None
            route = self.watch.route
        sc, run = self.scenario, self.scenario.run
        terminal = st is not None and st.phase in TERMINAL
        t_first = changes[0][0] if changes else 0.0
        t_end = st.stamp if st else t_first
        phases = phase_durations(changes, t_end)
        fp = [pose.x, pose.y, pose.theta] if pose else [math.nan] * 3
        t1 = self.t_done if self.t_done is not None else time.monotonic()
        loop_wall = t1 - self.t_first_pose if self.t_first_pose is not None else None
        start = [first.x, first.y, first.theta] if first else list(sc.start)
        goal = list(sc.goal) if taught is None else taught["pose"]
        kind = "scenario" if taught is None else "taught"
        if self.goal is not None:
            goal, kind = list(self.goal), self.goal_kind
        verdict = st.phase if terminal else "TIMEOUT"
        route_lost = route is not None and route.ends_route
        if route_lost:  # the route ended it: no recovery left, or no key found (as in process)
            verdict = "LOST"
        if goal is None:  # taught where the ground truth cannot say
            err: dict = {"position_error_m": None, "heading_error_deg": None}
            converged = false_done = None
            start_distance = None
        else:
            err = pose_errors(goal, fp)
            converged = (
                err["position_error_m"] <= run.tol_position_m
                and abs(err["heading_error_deg"]) <= run.tol_heading_deg
            )
            false_done = verdict == Phase.DONE.value and not converged
            start_distance = math.hypot(start[0] - goal[0], start[1] - goal[1])
        return {
            "scenario": sc.name,
            "verdict": verdict,
            "converged": converged,
            "false_done": false_done,
            "goal": kind,
            "taught": taught,
            "cannot_judge": None if goal is not None else f"taught: {taught['how']}",
            "tolerance": {"position_m": run.tol_position_m, "heading_deg": run.tol_heading_deg},
            "final_phase": st.phase if st else None,
            "reason": route.lost if route_lost else (st.reason if st else ""),
            **err,
            "distance_estimate_m": st.distance_estimate if st else None,
            "noise_estimate_px": st.noise_px if st else None,
            "final_pose": fp,
            "final_pose_seq": pose.seq if pose else None,
            "final_pose_by": final_by,
            "start_pose": start,
            "goal_pose": goal,
            "start_distance_m": start_distance,
            "steps": st.seq + 1 if st else 0,
            "sim_time_s": t_end - t_first,
            "wall_time_s": time.monotonic() - self.t0,
            # the loop alone: from the first step to the terminal state, without start-up
            "loop_wall_s": loop_wall,
            "loop_speed_x": (t_end - t_first) / loop_wall if loop_wall else None,
            "phases": phases,
            "features": "rendered",
            "transport": "zenoh",
            "phase_changes": [
                {"t": round(t - t_first, 6), "phase": p, "reason": r} for t, p, r in changes
            ],
            **({"route": _route_fields(route, verdict)} if route is not None else {}),
            **({"selfcal": _selfcal_fields(st)} if st and st.selfcal_cx is not None else {}),
        }


def _selfcal_fields(st: ControllerStateMsg) -> dict:
    """The online calibration's part of the metrics from the controller's last state."""
    return selfcal_metrics({f: getattr(st, f) for f in st.__struct_fields__})


def _route_fields(m: RouteStateMsg, verdict: str) -> dict:
    """The route's part of the metrics from its node's last state; the run ended by a DONE
    at the last key (the node's own DONE comes after) reached every key."""
    arrived = m.phase == "ARRIVED" or (verdict == Phase.DONE.value and m.phase == "LAST_KEY")
    return {
        "name": m.route,
        "keys_total": m.keys_total,
        "key_at_end": m.key,
        "keys_reached": m.switches + (1 if arrived else 0),
        "phase": "ARRIVED" if arrived else m.phase,
        "lost": m.lost,
        "losses": m.losses,
        "recoveries": m.recoveries,
    }


def route_goal(folder: str) -> tuple[float, float, float]:
    """The ground truth of a route's last key (ConfigError for a route taught on a robot)."""
    from episervo.errors import ConfigError
    from episervo.route.folder import load_route

    truth = load_route(folder).keys[-1].pose_truth
    if truth is None:
        raise ConfigError("the route has no ground truth (taught on a robot)", source=folder)
    return truth


def parser():
    p = node_parser("episervo-judge", "Simulation judge: verdict vs ground truth -> metrics.")
    p.add_argument("--scenario", default="paper", help="built-in scenario name or .toml path")
    p.add_argument("--out", required=True, help="metrics.json to write")
    p.add_argument(
        "--delay-frames",
        type=int,
        default=0,
        metavar="D",
        help="the base's --delay-frames: the final pose is D steps after the terminal frame",
    )
    p.add_argument(
        "--final-pose",
        choices=("seq", "rest"),
        default="seq",
        help="seq: the pose of the terminal frame's step (+ D); rest: the first pose after "
        "the terminal state at which the robot stands still (a camera that numbers its own "
        "frames, e.g. a ROS 2 robot's); either: the newest after 2 s",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--goal", type=pose_arg, help="judge this pose instead (X,Y,TH; 45deg)")
    g.add_argument("--route", metavar="FOLDER", help="judge the route's last key's true pose")
    return p


def entry(argv=None) -> int:
    return run_node(
        lambda a, opt, stop: JudgeNode(
            opt,
            stop,
            scenario=load_scenario(a.scenario),
            out=Path(a.out),
            delay_frames=a.delay_frames,
            final_pose=a.final_pose,
            goal=route_goal(a.route) if a.route else a.goal,
            goal_kind="route" if a.route else "given",
        ),
        parser(),
        argv,
    )


if __name__ == "__main__":
    raise SystemExit(entry())
