"""The real camera driver (OpenCV VideoCapture), with a video file of rendered frames in
place of a device: its playback rate and counts, and a launch whose controller servos from
it until the file is pulled away."""

import json
import math
import os
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import wait_for

ROOT = Path(__file__).resolve().parents[1]
FPS = 30.0


def rendered_video(tmp_path: Path, n: int, size_offset: int = 0) -> tuple[Path, Path, Path]:
    """(video, calibration, desired image): ``n`` frames of the paper scenario along the
    start of its ideal run, lossless (FFV1), at FPS; frames ``size_offset`` px larger than
    the calibration on each side (a sensor bigger than the calibrated window)."""
    from episervo.camera import save_calibration
    from episervo_sim.runner import run_scenario
    from episervo_sim.scenario import load_scenario
    from episervo_sim.virtual_camera import VirtualCamera

    sc = load_scenario("paper")
    run = run_scenario(sc.with_run(max_time_s=n / FPS + 1))
    poses = [(r[1], r[2], r[3]) for r in run.rows][:n]
    vcam = VirtualCamera(sc)
    cal = tmp_path / "camera.toml"
    save_calibration(vcam.camera, cal)
    desired = tmp_path / "desired.png"
    cv2.imwrite(str(desired), vcam.image(sc.goal))
    W, H = vcam.camera.width + 2 * size_offset, vcam.camera.height + 2 * size_offset
    video = tmp_path / "run.mkv"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), FPS, (W, H), isColor=False)
    assert w.isOpened()
    for p in poses:
        img = vcam.image(p)
        w.write(cv2.copyMakeBorder(img, *([size_offset] * 4), cv2.BORDER_CONSTANT, value=77))
    w.release()
    return video, cal, desired


def test_a_video_file_plays_at_its_rate_cropped_to_the_calibration(tmp_path):
    from episervo.camera import load_calibration
    from episervo.drivers.capture import CaptureCamera

    n = 45
    video, cal, desired = rendered_video(tmp_path, n, size_offset=8)
    cam = CaptureCamera(str(video), load_calibration(cal))
    stamps, frames = [], []
    end = time.monotonic() + 60
    while cam.status()["state"] != "ended" and time.monotonic() < end:
        img = cam.grab()
        if img is not None:
            stamps.append(cam.last_stamp)
            frames.append(img)
    st = cam.status()
    cam.close()
    assert st["state"] == "ended" and st["fps"] == FPS, st
    # every frame accounted for: published, or skipped to keep the file's rate (and counted)
    assert st["frames"] + st["dropped"] == n and st["frames"] == len(frames), st
    assert all(f.shape == (640, 640) and f.dtype == np.uint8 for f in frames)
    # the centred crop takes the calibrated window: the frame's border (grey 77) is gone
    first = cv2.imread(str(desired), cv2.IMREAD_GRAYSCALE)
    assert frames[0][0, 0] == first[0, 0] == 0  # outside the rim: black, not the border
    # never faster than the file's rate (the pace comes from the file, not the loop)
    span = stamps[-1] - stamps[0]
    assert span >= (n - 1 - st["dropped"]) / FPS * 0.95 - 1e-3, span
    print(
        f"{len(frames)} frames in {span:.2f} s ({(len(frames) - 1) / span:.1f} fps), "
        f"{st['dropped']} dropped"
    )


def test_a_missing_source_is_disconnected_and_retried_with_backoff(tmp_path):
    from episervo.camera import default_camera
    from episervo.drivers.capture import CaptureCamera

    cam = CaptureCamera(str(tmp_path / "none.mkv"), default_camera())
    end = time.monotonic() + 10
    while cam.status()["reopen_attempts"] < 2 and time.monotonic() < end:
        assert cam.grab() is None
    st = cam.status()
    cam.close()
    assert st["state"] == "disconnected" and "cannot open" in st["reason"], st
    assert st["reopen_attempts"] >= 2 and cam.backoff > 0.5, st


@pytest.mark.slow
@pytest.mark.multiprocess
def test_a_launch_servos_from_a_video_file_and_stops_when_it_is_pulled_away(tmp_path):
    """episervo_services.camera --source FILE in place of the virtual camera: the controller servos
    from the file's frames; pulling the file away mid-run disconnects the camera (its status
    says so), the tracker says LOST, and the base stops."""
    from conftest import client
    from episervo.launch.isolation import free_port
    from episervo.messages import ControllerStateMsg, MatchesMsg, OdometryMsg
    from conftest import status_of
    from test_services import Background, connect_of

    n = 300  # 10 s of video: loaded, the realtime pipeline took over 5 s to move the base
    video, cal, desired = rendered_video(tmp_path, n)
    port = free_port()
    launch = tmp_path / "video.toml"
    launch.write_text(f"""
[launch]
robot = "vid"
connect = "tcp/127.0.0.1:{port}"
max_wall_s = 120

[[process]]
name = "router"
role = "router"
module = "episervo_services.router"
args = ["--listen", "{{connect}}"]

[[process]]
name = "base"
role = "base"
module = "episervo_services.base"
args = ["--scenario", "paper", "--clock", "realtime"]

[[process]]
name = "camera"
role = "camera"
module = "episervo_services.camera"
args = ["--clock", "realtime", "--source", "{video}", "--calibration", "{cal}"]

[[process]]
name = "tracker"
role = "tracker"
module = "episervo_services.tracker"
args = ["--desired", "{desired}", "--image-timeout", "1.0"]

[[process]]
name = "controller"
role = "controller"
module = "episervo_services.controller"
""")
    run = tmp_path / "run"
    odom, states, lost = [], [], []
    lock = threading.Lock()
    with Background(launch, run) as bg, client(connect_of(run), robot="vid") as c:

        def keep(into, pred=lambda m: True):
            def cb(m):
                if pred(m):
                    with lock:
                        into.append((time.monotonic(), m))

            return cb

        c.subscribe(c.keys.odom, OdometryMsg, keep(odom))
        c.subscribe(c.keys.state, ControllerStateMsg, keep(states))
        c.subscribe(c.keys.matches, MatchesMsg, keep(lost, lambda m: m.status == "LOST"))
        # the controller servos from the file: its commands move the base
        assert wait_for(
            lambda: any(math.hypot(m.vx, m.vy) + abs(m.omega) > 0.01 for _, m in odom), 90
        ), "the base never moved"
        cam = status_of(c, "camera")
        assert cam["state"] == "streaming" and cam["fps"] == FPS, cam
        os.remove(video)  # the cable is pulled
        t_pull = time.monotonic()
        assert wait_for(lambda: status_of(c, "camera").get("state") == "disconnected", 10)
        # the LOST that follows the pull (a loaded machine may have lost track before it,
        # "0 verified pairs": that one is not what this test is about)

        def lost_after_pull():
            with lock:
                return [(t, m) for t, m in lost if t > t_pull and "no camera image" in m.reason]

        assert wait_for(lambda: bool(lost_after_pull()), 10), (
            "the tracker did not say LOST (no camera image) after the pull",
            [m.reason for _, m in lost],
        )

        def still_since():
            with lock:
                after = [(t, m) for t, m in odom if t > t_pull]
            moving = [t for t, m in after if math.hypot(m.vx, m.vy) + abs(m.omega) > 0]
            return after and (not moving or after[-1][0] - moving[-1] > 1.0)

        assert wait_for(still_since, 15), "the base did not stop"
        cam = status_of(c, "camera")
        bg.stop()
    assert cam["state"] == "disconnected" and "gone" in cam["reason"], cam
    assert cam["frames"] > 0 and cam["frames"] + cam["dropped"] <= n, cam
    after_pull = lost_after_pull()
    assert after_pull and "no camera image" in after_pull[0][1].reason
    with lock:
        moved = [m for _, m in odom if math.hypot(m.vx, m.vy) + abs(m.omega) > 0]
    assert moved, "the controller never commanded motion"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["robot"] == "vid"
    print(
        f"camera: {cam['frames']} frames, {cam['dropped']} dropped; tracker LOST "
        f"{after_pull[0][0] - t_pull:.2f} s after the pull"
    )
