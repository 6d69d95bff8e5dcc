"""A fleet on one network: three robots, one router, one recorder for all."""

import json
import math
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from conftest import free_endpoint, router, wait_for
from episervo.launch import launch
from episervo.runtime import ZenohOptions

pytestmark = pytest.mark.multiprocess

ROOT = Path(__file__).resolve().parents[1]

#: each robot its own goal and start in the paper hall: a command that reached another
#: robot would move it away from its own goal
FLEET = {
    "r1": ((0.0, 0.0, 0.0), (3.0, 2.0, math.radians(30))),
    "r2": ((4.0, -3.0, 0.6), (1.0, -0.5, -0.2)),
    "r3": ((-6.0, 5.0, -1.2), (-3.0, 2.5, 0.3)),
}


def robot_files(tmp_path: Path, robot: str) -> Path:
    """A scenario file with the robot's goal and start, and a lockstep launch of it."""
    goal, start = FLEET[robot]
    sc = (ROOT / "sim" / "scenarios" / "paper.toml").read_text()
    sc = sc.replace("pose = [0.0, 0.0, 0.0]", f"pose = {list(goal)}")
    sc = sc.replace("pose = [10.0, 7.0, 0.7853981633974483]", f"pose = {list(start)}")
    assert str(list(goal)) in sc and str(list(start)) in sc
    scen = tmp_path / f"{robot}.toml"
    scen.write_text(sc.replace('name = "paper"', f'name = "{robot}"'))
    lf = (ROOT / "deploy" / "sim.toml").read_text().replace('"paper"', json.dumps(str(scen)))
    path = tmp_path / f"{robot}-launch.toml"
    path.write_text(lf)
    return path


@pytest.mark.slow
def test_three_robots_on_one_router_converge_with_no_cross_talk(tmp_path):
    """Three launches join one router (`launch --robot NAME --connect EP`), one recorder
    records them all. Each converges to its own goal, each base received exactly the
    commands of its own controller, `status --all-robots` shows the three, and the one
    recording holds every robot's images as their cameras counted them."""
    from episervo.cli.robot_cmds import fleet_rows
    from episervo.recording import recording_info
    from episervo_services.tools import fleet_status

    ep = free_endpoint()
    rec_path = tmp_path / "fleet.mcap"
    results: dict[str, int] = {}
    stops = {r: threading.Event() for r in FLEET}
    with router(ep):
        rec = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "episervo_services.recorder",
                "-o",
                str(rec_path),
                "--keys",
                "episervo/**",
                "--name",
                "fleet-recorder",
                "--connect",
                ep,
                "--robot",
                "fleet",
                "--run-dir",
                str(tmp_path),
            ],
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            stderr=open(tmp_path / "recorder.log", "w"),
        )
        try:
            opt = ZenohOptions(connect=(ep,), robot="fleet")
            assert wait_for(lambda: "fleet" in fleet_status(opt, 1.0), 60), "no recorder"

            def run(robot):
                results[robot] = launch(
                    str(robot_files(tmp_path, robot)),
                    out=str(tmp_path / robot),
                    quiet=True,
                    stop=stops[robot],
                    robot=robot,
                    connect=ep,
                )

            threads = [threading.Thread(target=run, args=(r,), daemon=True) for r in FLEET]
            for t in threads:
                t.start()
            seen: list = []

            def three_controllers():
                rows = fleet_rows(fleet_status(opt, 1.0))
                seen[:] = rows
                return sum("controller" in r["alive"] for r in rows) == 3

            assert wait_for(three_controllers, 120), seen
            assert {r["robot"] for r in seen} >= set(FLEET)
            for t in threads:
                t.join(600)
            assert all(not t.is_alive() for t in threads), "a run did not finish"
        finally:
            for s in stops.values():
                s.set()
            rec.send_signal(signal.SIGINT)
            try:
                rec.wait(60)
            except subprocess.TimeoutExpired:
                rec.kill()
    assert results == {r: 0 for r in FLEET}, results
    info = recording_info(rec_path)
    assert info["complete"]
    # what the recorder missed on the way (a frame dropped under congestion), by key, from
    # the gaps in seq (exact between the first and the last message of each key it received)
    counted = json.loads((tmp_path / "fleet-recorder.counters.json").read_text())
    missed = {**counted["missed"], **counted["answer_gaps"]}
    recorded_seqs = seqs_by_key(rec_path)
    for robot, (goal, _) in FLEET.items():
        out = tmp_path / robot
        m = json.loads((out / "metrics.json").read_text())
        assert m["converged"] and not m["false_done"], (robot, m["reason"])
        assert m["position_error_m"] <= 0.01 and abs(m["heading_error_deg"]) <= 0.1, robot
        fc = m["final_counters"]
        # no cross-talk: every command a base received came from its own controller
        assert fc["base"]["received_Twist"] == fc["controller"]["published_Twist"], (robot, fc)
        ch = info["channels"]
        for key, node, counter in (
            ("camera/image", "camera", "published_Image"),
            ("base/cmd_vel", "controller", "published_Twist"),
            ("tracker/matches", "tracker", "published_Matches"),
        ):
            k = f"episervo/{robot}/{key}"
            # the fleet's recorder cannot ask another robot's nodes for their counts, and says
            # so (a numbered key's published is None, with why): what it missed is exact
            # between the first and the last message it received on a key (each seq recorded
            # or counted in a gap; a lockstep camera may skip a number, a tracker pass over a
            # frame, so that window is not the published count), and what a publisher put
            # before or after that window (a new publisher's first messages while its route
            # to the recorder is made) is not claimed either way
            why = counted["missed_why"].get(k)
            assert why is None or (why["published"] is None and why["unknown_why"]), why
            seqs = recorded_seqs[k]
            window = max(seqs) - min(seqs) + 1
            assert len(seqs) + missed.get(k, 0) == window, (k, missed.get(k, 0), window)
            assert ch[k]["count"] <= fc[node][counter], (k, ch[k]["count"], fc[node][counter])


def seqs_by_key(path: Path) -> dict[str, set[int]]:
    """The distinct seq numbers of each key's messages in the recording at ``path`` (read
    once, payloads not decoded: the seq is peeked from the header)."""
    from episervo.messages import peek_seq
    from episervo.recording import read_recording

    out: dict[str, set[int]] = {}
    for m in read_recording(path, decode_images=False).messages:
        seq = peek_seq(m.payload)
        if seq is not None:
            out.setdefault(m.key, set()).add(seq)
    return out
