"""The simulation's judge after ``teach``: it scores the pose the taught image was taken at,
or says it cannot judge; never the scenario's goal (a false DONE 12 m away)."""

import json
import math
import threading
import time

import numpy as np
import pytest

from conftest import client, free_endpoint, router, wait_for
from episervo.messages import ControllerStateMsg, ImageMsg, PoseMsg, TeachMsg
from episervo.runtime import ZenohOptions

pytestmark = pytest.mark.multiprocess


class Judged:
    """A JudgeNode of the paper scenario on its own router, run on a thread, and a client
    that plays the base, the tracker and the controller to it."""

    def __init__(self, tmp_path):
        self.out = tmp_path / "metrics.json"
        self.ep = free_endpoint()

    def __enter__(self):
        from episervo_sim.judge import JudgeNode
        from episervo_sim.scenario import load_scenario

        self._router = router(self.ep).__enter__()
        self.c = client(self.ep).__enter__()
        self.stop = threading.Event()
        self.node = JudgeNode(
            ZenohOptions(connect=(self.ep,)),
            self.stop,
            scenario=load_scenario("paper"),
            out=self.out,
        )
        self.node.__enter__()
        self.th = threading.Thread(target=self.node.run, daemon=True)
        self.th.start()
        k = self.c.keys
        self.pubs = {
            a: self.c.publisher(getattr(k, a), block=True)
            for a in ("pose", "teach", "desired", "state")
        }
        assert self.c.wait_matched(list(self.pubs.values()), 10)
        self.n_poses = 0
        return self

    def pose(self, seq: int, stamp: float, x: float, y: float, theta: float) -> None:
        self.pubs["pose"].put(PoseMsg(stamp, seq, x, y, theta))
        self.n_poses += 1
        n = self.n_poses
        assert wait_for(lambda: len(self.node.history.poses) >= n, 10)

    def teach(self, stamp: float) -> None:
        self.pubs["teach"].put(TeachMsg(time.time()))
        assert wait_for(lambda: self.node.teach_seen, 10)
        img = np.zeros((64, 64), np.uint8)
        self.pubs["desired"].put(ImageMsg.from_array(img, stamp, -1))
        assert wait_for(lambda: self.node.taught is not None, 10)

    def done(self, seq: int, stamp: float, then=None) -> dict:
        """The terminal state; ``then(j)`` plays on while the judge has not finished."""
        st = ControllerStateMsg(
            stamp=stamp,
            seq=seq,
            phase="DONE",
            reason="arrived",
            xi=0.0,
            s=0.1,
            n_pairs=100,
            vx=0,
            vy=0,
            omega=0.01,
        )
        self.pubs["state"].put(st)
        deadline = time.monotonic() + 20
        while then is not None and self.th.is_alive() and time.monotonic() < deadline:
            then(self)
        self.th.join(20)
        assert not self.th.is_alive(), "the judge did not finish"
        return json.loads(self.out.read_text())

    def __exit__(self, *exc):
        self.stop.set()
        self.th.join(10)
        self.node.__exit__(None, None, None)
        self.c.__exit__(None, None, None)
        self._router.__exit__(None, None, None)


START = (10.0, 7.0, math.radians(45))  # the paper's start: 12.2 m from its goal


def test_taught_in_lockstep_the_goal_is_the_pose_of_the_taught_frame(tmp_path):
    """Taught at the start and DONE there at once: the judge scores the taught pose (found
    exactly by the frame's stamp), not the scenario's goal 12.2 m away."""
    with Judged(tmp_path) as j:
        for k in range(10):
            j.pose(k, k / 30, *START)
        j.teach(stamp=5 / 30)
        m = j.done(9, 9 / 30)
    assert m["goal"] == "taught" and m["taught"]["pose"] == list(START)
    assert "step 5" in m["taught"]["how"]
    assert m["goal_pose"] == list(START) and m["position_error_m"] == 0.0
    assert m["converged"] is True and m["false_done"] is False, m
    assert m["cannot_judge"] is None


def test_taught_in_real_time_while_moving_the_judge_says_it_cannot_judge(tmp_path):
    """Real time: the taught frame's capture time falls between two poses 5 cm apart (more
    than half the 2 cm tolerance): the goal is not known, so no verdict on the ground truth,
    rather than a wrong one."""
    with Judged(tmp_path) as j:
        for k in range(5):
            j.pose(k, 100.0 + k * 0.01, START[0] + 0.05 * k, START[1], START[2])
        captured = time.time()  # between pose 4's arrival and pose 5's
        j.pose(5, 100.05, START[0] + 0.25, START[1], START[2])
        j.teach(stamp=captured)
        m = j.done(5, 100.05)
    assert m["goal"] == "taught" and m["taught"]["pose"] is None
    assert m["converged"] is None and m["false_done"] is None and m["verdict"] == "DONE"
    assert m["cannot_judge"].startswith("taught: the robot moved 50.0 mm"), m["cannot_judge"]
    assert m["position_error_m"] is None


def test_taught_in_real_time_standing_still_is_judged_by_capture_time(tmp_path):
    with Judged(tmp_path) as j:
        for k in range(3):
            j.pose(k, 100.0 + k * 0.01, *START)
        captured = time.time()
        j.pose(3, 100.03, *START)
        j.teach(stamp=captured)
        j.pose(4, 100.04, START[0] + 0.001, START[1], START[2])  # then 1 mm on
        m = j.done(4, 100.04)
    assert m["goal"] == "taught" and "capture time (step 2" in m["taught"]["how"]
    assert m["converged"] is True and abs(m["position_error_m"] - 0.001) < 1e-9, m


def test_without_a_teach_the_scenario_goal_is_judged(tmp_path):
    """The tracker's desired image loaded from a file is announced too: it changes nothing."""
    with Judged(tmp_path) as j:
        for k in range(3):
            j.pose(k, k / 30, *START)
        j.pubs["desired"].put(ImageMsg.from_array(np.zeros((8, 8), np.uint8), time.time(), -1))
        m = j.done(2, 2 / 30)
    assert m["goal"] == "scenario" and m["taught"] is None
    assert m["converged"] is False and m["false_done"] is True  # DONE 12.2 m from the goal
    assert abs(m["position_error_m"] - math.hypot(10, 7)) < 1e-9


def test_a_camera_numbering_its_own_frames_is_judged_where_the_robot_came_to_rest(tmp_path):
    """Real time: the camera numbers its frames itself, so the base's pose of the terminal
    frame's seq is another instant (here 30 cm before the goal: seconds earlier). The judge
    sees the stamps differ and scores the pose where the robot came to rest, not that one (a
    false verdict in session 16's CI: DONE at 0.7 mm judged as not converged)."""
    goal = (0.0, 0.0, 0.0)
    with Judged(tmp_path) as j:
        for k in range(20):  # the base's steps: driving in, 3 cm a step, on the goal at 10
            j.pose(k, k / 30, max(0.0, 0.3 - 0.03 * k), 0.0, 0.0)
        step = [20]
        pace = threading.Event()

        def standing(j):  # the base publishes on at the goal
            j.pose(step[0], step[0] / 30, *goal)
            step[0] += 1
            pace.wait(1 / 30)  # the scenario's frame period, not a sync

        m = j.done(0, time.time(), then=standing)  # the camera's frame 0: the end
    assert m["final_pose_by"] == "rest", m
    assert m["position_error_m"] == 0.0 and m["converged"] is True and m["false_done"] is False


def test_in_lockstep_the_pose_of_the_terminal_frame_is_judged(tmp_path):
    """Lockstep: the pose of the terminal frame's seq has its stamp: that pose is scored,
    even though the base has moved on since (the newest pose is 1 m away)."""
    with Judged(tmp_path) as j:
        for k in range(10):
            j.pose(k, k / 30, *START)
        j.pose(10, 10 / 30, START[0] + 1.0, START[1], START[2])
        m = j.done(9, 9 / 30)
    assert m["final_pose_by"] == "seq" and m["final_pose_seq"] == 9, m
    assert m["final_pose"] == list(START)
