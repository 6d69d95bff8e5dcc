"""A route taught on a live robot over Zenoh: the robot driven by Twists on the teleop
role's key (as `episervo teleop` sends them), `route teach` without --via taking the keys
from the camera over the launch's secure router, and the route repeated to within 1 cm."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from conftest import wait_for

ROOT = Path(__file__).resolve().parents[1]
START = (2.0, 1.5, 0.0)

#: the shipped teaching launch (router, realtime base and camera, no controller)
LAUNCH = ROOT / "deploy" / "teach.toml"


@pytest.mark.slow
@pytest.mark.multiprocess
def test_a_route_taught_live_with_scripted_teleop_repeats_to_within_1_cm(tmp_path):
    from episervo.launch import launch
    from episervo.messages import OdometryMsg, TwistMsg
    from episervo.route.folder import load_route
    from episervo.runtime import Node, ZenohOptions
    from episervo.runtime.discovery import discover
    from episervo_services.route_teach import teach_live
    from episervo_sim.route_repeat import repeat_route
    from episervo_sim.scenario import load_scenario
    from test_services import Background, connect_of

    class Secure(Background):  # the launch's own deployment, as `episervo launch` makes
        def _run(self, path):
            self.rc = launch(str(path), out=str(self.out), quiet=True, stop=self.stop_event)

    path, out, folder = tmp_path / "teach.toml", tmp_path / "run", tmp_path / "route"
    text = LAUNCH.read_text()
    assert f'"--start", "{START[0]:g},{START[1]:g},{START[2]:g}"' in text  # where it starts
    path.write_text(text)
    with Secure(path, out):
        connect_of(out)
        assert wait_for(lambda: (out / "pids.json").exists(), 120)

        def opt(role: str) -> ZenohOptions:
            found = discover(str(out), None, role)
            assert found.config, "the launch is secure by default"
            return ZenohOptions(connect=(), config=found.config, robot=found.robot)

        odom: list[OdometryMsg] = []
        stop_teach, first_key, taught = threading.Event(), threading.Event(), []

        def teach() -> None:
            def said(line: str) -> None:  # its first line: the first key
                first_key.set()

            taught.append(teach_live(opt("viewer"), folder, stop=stop_teach, progress=said))

        teacher = threading.Thread(target=teach, daemon=True)
        with Node("person", opt("teleop"), liveliness=False) as person:
            person.subscribe(person.keys.odom, OdometryMsg, odom.append)
            pub = person.publisher(person.keys.teleop)
            assert wait_for(lambda: len(odom) > 3, 60), "no odometry"
            teacher.start()
            # the teach has its first key, the robot standing at the start, before it moves
            assert first_key.wait(60), "route teach took no first key"

            def drive(vx: float, vy: float, until) -> None:
                """One teleop Twist per odometry message (the base's 50 Hz), until ``until``
                holds for the newest odometry (bounded: 30 s of messages)."""
                for k in range(1500):
                    seen = len(odom)
                    if until(odom[-1]):
                        return
                    pub.put(TwistMsg(0.0, k, vx, vy, 0.0))
                    assert wait_for(lambda: len(odom) > seen, 5), "the base went silent"
                pytest.fail(f"the base did not get there: {odom[-1]}")

            x0, y0 = odom[-1].x, odom[-1].y
            drive(0.3, 0.0, lambda m: m.x - x0 >= 0.8)  # forward 0.8 m
            drive(0.0, 0.3, lambda m: m.y - y0 >= 0.5)  # then left 0.5 m: a corner
            n = len(odom)
            drive(0.0, 0.0, lambda m: len(odom) > n + 60)  # stopped, by hand
            assert odom[-1].vx == odom[-1].vy == 0.0
            stop_teach.set()
            teacher.join(60)
        assert taught, "route teach did not end"
        route = taught[0]

    # a start key, and the last where the robot stopped: "end of the route", or the reason
    # its frame took a key for (the corner's "turn" when a loaded computer tracked no frame
    # between the corner and the end; tests/test_route.py checks the corner's key alone)
    chosen = [k.chosen for k in route.keys]
    assert chosen[0] == "start" and len(chosen) >= 2, chosen
    assert chosen[-1] == "end of the route" or chosen[-1].startswith("turn"), chosen
    assert not any("last key's 0 features" in c for c in chosen), chosen
    assert 1.2 < route.length_m < 1.6, route.length_m
    loaded = load_route(folder)
    assert [k.image for k in loaded.keys] == [k.image for k in route.keys]
    assert (folder / "truth_path.csv").is_file()
    last = route.keys[-1].pose_truth
    assert last is not None and abs(last[0] - START[0] - 0.8) < 0.1, last

    # repeated in process from near its start: ends at the last key's pose within 1 cm
    sc = load_scenario("paper").with_run(features="rendered")
    start = (START[0] - 0.1, START[1] + 0.05, START[2] + 0.1)
    res = repeat_route(sc, loaded, start=start)
    m = res.metrics
    assert m["verdict"] == "DONE" and m["converged"] and not m["false_done"], m["reason"]
    assert m["position_error_m"] < 0.01 and abs(m["heading_error_deg"]) < 0.1, m
    assert m["route"]["keys_reached"] == len(route.keys)
