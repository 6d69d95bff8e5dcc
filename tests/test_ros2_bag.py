"""``export ros2`` and ``import ros2``: a recorded run as a rosbag2 folder that rosbags and
rclpy read, and back into a recording that ``rerun`` and ``report`` read as the original;
bad input in one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from episervo.messages import (
    CalibrationMsg,
    ControllerStateMsg,
    ImageMsg,
    MatchesMsg,
    PoseMsg,
    TwistMsg,
    decode,
)
from episervo.recording import ImagePolicy, McapRecorder, read_recording

ROBOT = "t"
FRAMES = 8


def recorded_run(path: Path, frames: int = FRAMES) -> Path:
    """A recording as a lockstep launch writes one, made in-process: the rendered paper hall
    on a short path near the goal, the tracker's matches, the controller's commands and
    states (what ``rerun`` reproduces), odometry and the true pose. Returns the calibration
    file written beside it."""
    from conftest import odometry
    from episervo.camera import save_calibration
    from episervo.control import ControllerConfig, EpipolarController
    from episervo.tracking import PanoramicTracker, TrackerConfig
    from episervo_sim.scenario import load_scenario
    from episervo_sim.virtual_camera import VirtualCamera

    sc = load_scenario("paper")
    vc = VirtualCamera(sc)
    cam = vc.camera
    desired = vc.desired_image(sc.goal)
    trk = PanoramicTracker(cam, desired, TrackerConfig(), seed=0)
    ctrl = EpipolarController(cam, ControllerConfig())
    rec = McapRecorder(path)
    k, t0 = f"episervo/{ROBOT}", 5_000_000_000
    rec.write(f"{k}/camera/calibration", CalibrationMsg.from_camera(cam, 0.0).encode(), t0)
    rec.write(f"{k}/tracker/desired", ImageMsg.from_array(desired, 0.0, -1).encode(), t0 + 1)
    start = np.array([1.2, 0.8, 0.3])
    for i in range(frames):
        st = i / 30
        pose = start + i * np.array([-0.01, -0.005, -0.004])
        img = vc.image(tuple(pose))
        m = trk.step(img)
        order = np.argsort(m.ids, kind="stable")
        cmd = ctrl.step(m.desired_px[order], m.current_px[order], 1 / 30, ids=m.ids[order])
        s = ctrl.state
        odo = pose - start
        msgs = [
            ("camera/image", ImageMsg.from_array(img, st, i)),
            (
                "tracker/matches",
                MatchesMsg(
                    stamp=st,
                    seq=i,
                    status=m.status.value,
                    reason=m.reason,
                    ids=m.ids,
                    desired_px=m.desired_px,
                    current_px=m.current_px,
                    quality=m.quality.astype(np.float32),
                    compute_ms=2.5,
                ),
            ),
            ("base/cmd_vel", TwistMsg(st, i, cmd.vx, cmd.vy, cmd.omega)),
            (
                "controller/state",
                ControllerStateMsg(
                    stamp=st,
                    seq=i,
                    phase=s.phase.value,
                    reason=s.reason,
                    xi=s.xi,
                    s=s.s,
                    n_pairs=s.n_pairs,
                    vx=cmd.vx,
                    vy=cmd.vy,
                    omega=cmd.omega,
                    heading_estimate=s.heading_estimate,
                ),
            ),
            ("base/odom", odometry(st, i, x=odo[0], y=odo[1], theta=odo[2], vx=cmd.vx)),
            ("sim/pose", PoseMsg(st, i, *pose)),
        ]
        for n, (key, msg) in enumerate(msgs):
            rec.write(f"{k}/{key}", msg.encode(), t0 + (i + 1) * 33_000_000 + n)
    rec.write(f"{k}/tracker/status", b"not a message", t0 + (frames + 2) * 33_000_000)
    rec.close()
    cal = path.with_name("camera.toml")
    save_calibration(cam, cal)
    return cal


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """(recording, its calibration file, the bag exported from it, its export summary)."""
    from episervo.ros2.bag import export_ros2

    d = tmp_path_factory.mktemp("ros2bag")
    rec = d / "session.mcap"
    cal = recorded_run(rec)
    summary = export_ros2([rec], d / "bag")
    return rec, cal, d / "bag", summary


def test_every_message_of_the_export_deserialises_with_the_bags_own_definitions(run):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    rec, _, bag, summary = run
    assert (bag / "metadata.yaml").is_file()
    assert summary["skipped"] == {f"episervo/{ROBOT}/tracker/status": 1}, summary
    counts: dict[str, int] = {}
    with AnyReader([bag]) as r:  # its types come from the bag's definitions, not ours
        types = {c.topic: c.msgtype for c in r.connections}
        for c, _, raw in r.messages():
            r.deserialize(raw, c.msgtype)
            counts[c.topic] = counts.get(c.topic, 0) + 1
    p = f"/{ROBOT}"
    assert types == {
        f"{p}/camera/calibration": "episervo_msgs/msg/Calibration",
        f"{p}/tracker/desired": "sensor_msgs/msg/Image",
        f"{p}/camera/image": "sensor_msgs/msg/Image",
        f"{p}/tracker/matches": "episervo_msgs/msg/Matches",
        f"{p}/base/cmd_vel": "geometry_msgs/msg/TwistStamped",
        f"{p}/controller/state": "episervo_msgs/msg/ControllerState",
        f"{p}/base/odom": "nav_msgs/msg/Odometry",
        f"{p}/ground_truth": "nav_msgs/msg/Odometry",
        "/tf": "tf2_msgs/msg/TFMessage",
    }
    assert counts["/tf"] == 2 * FRAMES and counts[f"{p}/camera/image"] == FRAMES
    n = len(read_recording(rec).messages) - 1 + 2 * FRAMES  # all but the status, and /tf
    assert sum(counts.values()) == summary["messages"] == n
    with open(next(bag.glob("*.mcap")), "rb") as f:
        s = make_reader(f).get_summary()
    assert {sc.encoding for sc in s.schemas.values()} == {"ros2msg"}
    assert {ch.message_encoding for ch in s.channels.values()} == {"cdr"}
    assert {c.compression for c in s.chunk_indexes} == {"zstd"}
    from rosbags.rosbag2 import Reader

    with Reader(bag) as r:  # ros2 bag play publishes with these
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in r.connections}
    assert {t for t, q in qos.items() if q.reliability.name == "BEST_EFFORT"} == {
        f"{p}/camera/image",
        f"{p}/tracker/desired",
    }
    assert qos[f"{p}/base/cmd_vel"].reliability.name == "RELIABLE"


def test_every_wire_message_round_trips_through_its_episervo_msgs_definition():
    from rosbags.typesys import get_types_from_msg
    from wire_samples import wire_samples

    from episervo.messages import ALL_MESSAGES
    from episervo.ros2 import cdr, msgdefs

    defs = msgdefs.definitions()
    assert sorted(defs) == sorted(f"episervo_msgs/msg/{c.NAME}" for c in ALL_MESSAGES)
    for name, text in defs.items():  # each parses alone, the header first
        fields = get_types_from_msg(text, name)[name][1]
        assert fields[0] == ("header", fields[0][1]) and "std_msgs/msg/Header" in str(fields[0])
    from rosidl_adapter.parser import parse_message_string  # ROS 2's own .msg parser

    for name, text in defs.items():
        assert parse_message_string(msgdefs.PACKAGE, name.rsplit("/", 1)[1], text).fields
    assert "float64[<=1] compute_ms  # " in defs["episervo_msgs/msg/Matches"]
    assert "rows of 2 columns, flattened row-major" in defs["episervo_msgs/msg/Matches"]
    for m in wire_samples():
        name = msgdefs.ros_typename(type(m))
        back = msgdefs.from_ros(cdr.decode(name, cdr.encode(name, msgdefs.to_ros(m))), type(m))
        assert back.encode() == m.encode(), name


def _raw(bag: Path, topic: str) -> list[tuple[int, bytes]]:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == topic]
        return [(t, bytes(raw)) for _, t, raw in r.messages(connections=conns)]


def test_rclpy_decodes_the_standard_topics_and_the_frames_are_the_recordings(run):
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image

    rec, _, bag, _ = run
    msgs = read_recording(rec).messages
    k = f"episervo/{ROBOT}"
    images = [decode(m.payload, ImageMsg) for m in msgs if m.key == f"{k}/camera/image"]
    got = [deserialize_message(raw, Image) for _, raw in _raw(bag, f"/{ROBOT}/camera/image")]
    assert len(got) == len(images) == FRAMES
    for g, im in zip(got, images):
        assert (g.encoding, g.width, g.height, g.step) == ("mono8", im.width, im.height, im.width)
        assert bytes(g.data) == bytes(im.data)
        assert g.header.stamp.sec + g.header.stamp.nanosec * 1e-9 == pytest.approx(im.stamp)
    cmds = [decode(m.payload, TwistMsg) for m in msgs if m.key == f"{k}/base/cmd_vel"]
    for (_, raw), c in zip(_raw(bag, f"/{ROBOT}/base/cmd_vel"), cmds, strict=True):
        tw = deserialize_message(raw, TwistStamped)
        assert tw.header.frame_id == "base_link"
        assert (tw.twist.linear.x, tw.twist.linear.y, tw.twist.angular.z) == (c.vx, c.vy, c.omega)
    poses = [decode(m.payload, PoseMsg) for m in msgs if m.key == f"{k}/sim/pose"]
    for (_, raw), p in zip(_raw(bag, f"/{ROBOT}/ground_truth"), poses, strict=True):
        o = deserialize_message(raw, Odometry)
        assert (o.header.frame_id, o.child_frame_id) == ("world", "base_link")
        assert (o.pose.pose.position.x, o.pose.pose.position.y) == (p.x, p.y)
    o = deserialize_message(_raw(bag, f"/{ROBOT}/base/odom")[-1][1], Odometry)
    assert (o.header.frame_id, o.child_frame_id) == ("odom", "base_link")


def test_tf_composes_world_odom_base_link_to_the_true_pose(run):
    from episervo.ros2 import cdr

    _, _, bag, _ = run
    tfs = [cdr.decode(cdr.TF_MESSAGE, raw).transforms[0] for _, raw in _raw(bag, "/tf")]
    odom = [t for t in tfs if t.header.frame_id == "odom"]
    world = [t for t in tfs if t.header.frame_id == "world"]
    assert len(odom) == len(world) == FRAMES
    assert {t.child_frame_id for t in odom} == {"base_link"}
    assert {t.child_frame_id for t in world} == {"odom"}
    start = np.array([1.2, 0.8, 0.3])
    for i, (w, o) in enumerate(zip(world, odom)):
        yw, yo = cdr.quaternion_yaw(w.transform.rotation), cdr.quaternion_yaw(o.transform.rotation)
        c, s = np.cos(yw), np.sin(yw)
        ox, oy = o.transform.translation.x, o.transform.translation.y
        x = w.transform.translation.x + c * ox - s * oy
        y = w.transform.translation.y + s * ox + c * oy
        true = start + i * np.array([-0.01, -0.005, -0.004])
        assert np.allclose((x, y, yw + yo), true, atol=1e-12)


def test_import_of_the_export_reruns_and_reports_as_the_original(run, tmp_path):
    from episervo.report import latencies_of, read_series, report, state_curves, summarise
    from episervo.rerun import rerun
    from episervo.ros2.bag_import import ImportOptions, import_ros2

    rec, cal, bag, _ = run
    out = tmp_path / "back.mcap"
    r = import_ros2(bag, out, ImportOptions(image_topic=f"/{ROBOT}/camera/image", calibration=cal))
    assert r["robot"] == ROBOT and r["notes"] == []
    assert {k: r["counts"][k] for k in ("image", "cmd", "odom", "truth")} == dict.fromkeys(
        ("image", "cmd", "odom", "truth"), FRAMES
    )
    a, b = rerun(rec), rerun(out)
    assert a["identical"] == a["compared"] == FRAMES, a
    keys = ("frames", "compared", "not_compared", "identical", "max_abs_diff", "final_phase")
    assert {k: b[k] for k in keys} == {k: a[k] for k in keys}
    # the report of the import says what the original's does (its figures not drawn: 4 s)
    series = read_series(rec)
    curves = state_curves(series, (0.0, 0.0, 0.0))
    ra = summarise(rec, series, curves, latencies_of(series.events), (0.0, 0.0, 0.0))
    rb = report(out, tmp_path / "rb")
    for key in ("final_phase", "position_error_m", "heading_error_deg", "phases"):
        assert rb.get(key) == ra.get(key), key
    assert rb["messages"] == ra["messages"] - 1  # all but the status without a schema
    assert {"trajectory.png", "fig7_rotation.png", "fig4_start.png"} <= set(rb["figures"])
    # without a calibration file the bag's own is used
    b2 = tmp_path / "b2.mcap"
    import_ros2(bag, b2, ImportOptions(image_topic=f"/{ROBOT}/camera/image"))

    def calibration(path):
        (m,) = [m for m in read_recording(path).messages if m.key.endswith("/calibration")]
        return decode(m.payload, CalibrationMsg).to_camera()

    assert calibration(b2) == calibration(rec) == calibration(out)


def test_h264_frames_export_decoded_as_image(run, tmp_path):
    from episervo.ros2 import cdr
    from episervo.ros2.bag import export_ros2

    rec = tmp_path / "h264.mcap"
    w = McapRecorder(rec, images=ImagePolicy("h264"))
    for m in read_recording(run[0]).messages[:20]:  # three frames
        w.write(m.key, m.payload, m.log_time_ns)
    w.close()
    export_ros2([rec], tmp_path / "bag")
    decoded = [
        decode(m.payload, ImageMsg).to_array()
        for m in read_recording(rec).messages
        if m.key.endswith("/camera/image")
    ]
    got = [
        cdr.read_image(cdr.decode(cdr.IMAGE, raw))
        for _, raw in _raw(tmp_path / "bag", f"/{ROBOT}/camera/image")
    ]
    assert len(got) == len(decoded) == 3
    assert all(np.array_equal(g, d) for g, d in zip(got, decoded))  # what every reader sees


def test_compressed_images_export_as_compressed_image_with_their_bytes(run, tmp_path):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CompressedImage

    from episervo.messages import CompressedImageMsg
    from episervo.ros2.bag import export_ros2

    rec = tmp_path / "png.mcap"
    w = McapRecorder(rec, images=ImagePolicy("png"))
    for m in read_recording(run[0]).messages[:14]:  # the first two frames
        w.write(m.key, m.payload, m.log_time_ns)
    w.close()
    export_ros2([rec], tmp_path / "bag")
    stored = [
        decode(m.payload, CompressedImageMsg)
        for m in read_recording(rec, decode_images=False).messages
        if m.key.endswith("/camera/image")
    ]
    got = [
        deserialize_message(raw, CompressedImage)
        for _, raw in _raw(tmp_path / "bag", f"/{ROBOT}/camera/image")
    ]
    assert [(g.format, bytes(g.data)) for g in got] == [(s.format, s.data) for s in stored]


def _bag_with_image(path: Path, encoding: str, w: int, h: int) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    from episervo.ros2 import cdr

    ch = {"16UC1": 2, "mono8": 1}[encoding]
    img = cdr.msg_class(cdr.IMAGE)(
        header=cdr.header(1.0, "camera"),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=w * ch,
        data=np.zeros(w * h * ch, np.uint8),
    )
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as wr:
        c = wr.add_connection("/cam/image", cdr.IMAGE, typestore=cdr.typestore())
        wr.write(c, 1_000_000_000, cdr.encode(cdr.IMAGE, img))


def test_bad_input_is_one_line_and_leaves_no_file(run, tmp_path, capsys):
    from episervo.cli.main import main

    _, cal, bag, _ = run
    out = tmp_path / "x.mcap"
    _bag_with_image(tmp_path / "deep", "16UC1", 640, 640)
    _bag_with_image(tmp_path / "small", "mono8", 320, 240)
    cases = [
        (bag, f"/{ROBOT}/camera/imag", "no topic /t/camera/imag for the images; did you mean"),
        (bag, f"/{ROBOT}/base/cmd_vel", "is geometry_msgs/msg/TwistStamped; the images must be"),
        (
            tmp_path / "deep",
            "/cam/image",
            "image encoding '16UC1' not supported (episervo takes mono8, rgb8, bgr8",
        ),
        (tmp_path / "small", "/cam/image", "images are 320x240, the calibration is 640x640"),
        (tmp_path, "/cam/image", "not a rosbag2 folder"),
    ]
    for src, topic, words in cases:
        argv = ["import", "ros2", str(src), str(out), "--image-topic", topic, "--calibration"]
        assert main([*argv, str(cal)]) == 2
        err = capsys.readouterr().err.strip()
        assert words in err and "\n" not in err, err
        assert not out.exists() and not list(tmp_path.glob("x.mcap*"))
    import cv2

    cv2.imwrite(str(tmp_path / "small.png"), np.zeros((240, 320), np.uint8))
    argv = ["import", "ros2", str(bag), str(out), "--image-topic", f"/{ROBOT}/camera/image"]
    assert main([*argv, "--desired", str(tmp_path / "small.png")]) == 2
    assert "the desired image is 320x240, the calibration is 640x640" in capsys.readouterr().err
    assert not list(tmp_path.glob("x.mcap*"))
    assert (
        main(["import", "ros2", str(tmp_path / "small"), str(out), "--image-topic", "/cam/image"])
        == 2
    )
    assert (
        "no episervo_msgs/Calibration: give the camera's --calibration" in capsys.readouterr().err
    )


def test_cli_export_and_import(run, tmp_path, capsys):
    from episervo.cli.main import main
    from episervo.ros2 import msgdefs

    rec, cal, _, _ = run
    bag = tmp_path / "bag"
    assert main(["export", "ros2", str(rec), str(bag)]) == 0
    assert f"wrote {bag}/: " in capsys.readouterr().out
    assert main(["export", "ros2", str(rec), str(bag)]) == 2
    assert "exists" in capsys.readouterr().err
    pkg = tmp_path / "src" / "episervo_msgs"
    assert main(["export", "ros2", str(rec), str(bag), "--force", "--msg-package", str(pkg)]) == 0
    files = sorted(p for p in pkg.rglob("*") if p.is_file())
    # a .msg per wire message of the catalogue, package.xml and CMakeLists.txt
    assert len(list((pkg / "msg").glob("*.msg"))) == len(files) - 2 >= 12
    assert f"episervo_msgs package ({len(files)} files)" in capsys.readouterr().out
    assert (pkg / "msg" / "Matches.msg").read_text() == msgdefs.msg_text(MatchesMsg)
    assert '"msg/ControllerState.msg"' in (pkg / "CMakeLists.txt").read_text()
    assert "<version>" in (pkg / "package.xml").read_text()
    out = tmp_path / "back.mcap"
    argv = ["import", "ros2", str(bag), str(out), "--image-topic", f"/{ROBOT}/camera/image"]
    from episervo.ros2 import cdr

    cdr.typestore.cache_clear()  # as in a new process: the episervo_msgs types not registered
    msgdefs.register.cache_clear()
    assert main(argv) == 0
    assert f"{FRAMES} images, 1 desired, {FRAMES} commands" in capsys.readouterr().out
    assert main(argv) == 2 and main([*argv, "--force", "--desired-topic", ""]) == 0
    assert "rerun needs one" in capsys.readouterr().err
    assert json.loads(json.dumps(read_recording(out).complete)) is True


def test_a_fleet_recording_exports_each_robots_frames_apart_and_imports_one(run, tmp_path):
    from episervo.ros2 import cdr
    from episervo.ros2.bag import export_ros2
    from episervo.ros2.bag_import import ImportOptions, import_ros2

    fleet = tmp_path / "fleet.mcap"
    w = McapRecorder(fleet)
    for m in read_recording(run[0]).messages:
        for r in ("r1", "r2"):
            w.write(m.key.replace(f"episervo/{ROBOT}/", f"episervo/{r}/"), m.payload, m.log_time_ns)
    w.close()
    export_ros2([fleet], tmp_path / "bag")
    tfs = [
        cdr.decode(cdr.TF_MESSAGE, raw).transforms[0] for _, raw in _raw(tmp_path / "bag", "/tf")
    ]
    pairs = {(t.header.frame_id, t.child_frame_id) for t in tfs}
    assert pairs == {(f"{r}/odom", f"{r}/base_link") for r in ("r1", "r2")} | {
        ("world", f"{r}/odom") for r in ("r1", "r2")
    }
    out = tmp_path / "r2.mcap"
    r = import_ros2(tmp_path / "bag", out, ImportOptions(image_topic="/r2/camera/image"))
    assert r["robot"] == "r2" and r["counts"]["cmd"] == r["counts"]["odom"] == FRAMES, r
    keys = {m.key for m in read_recording(out).messages}
    assert keys == {
        f"episervo/r2/{k}"
        for k in (
            "camera/calibration",
            "camera/image",
            "tracker/desired",
            "tracker/matches",
            "controller/state",
            "base/cmd_vel",
            "base/odom",
            "sim/pose",
        )
    }


def test_a_robots_bag_without_episervo_types_imports_for_rerun(run, tmp_path):
    """A bag as a ROS 2 robot records it (sqlite3 storage, Humble's default): rgb8 images,
    unstamped Twist commands, odometry; the calibration and the desired image from files."""
    import cv2
    from rosbags.rosbag2 import StoragePlugin, Writer

    from episervo.rerun import rerun
    from episervo.ros2 import cdr
    from episervo.ros2.bag_import import ImportOptions, import_ros2

    rec, cal, _, _ = run
    msgs = read_recording(rec).messages
    frames = [decode(m.payload, ImageMsg) for m in msgs if m.key.endswith("/camera/image")][:3]
    (desired,) = [decode(m.payload, ImageMsg) for m in msgs if m.key.endswith("/desired")]
    cv2.imwrite(str(tmp_path / "taught.png"), desired.to_array())
    store = cdr.typestore()
    with Writer(tmp_path / "bag", version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        cam = w.add_connection("/camera/image_raw", cdr.IMAGE, typestore=store)
        cmd = w.add_connection("/cmd_vel", cdr.TWIST, typestore=store)
        odo = w.add_connection("/odom", cdr.ODOMETRY, typestore=store)
        for i, f in enumerate(frames):
            t = 1_700_000_000_000_000_000 + i * 33_000_000
            rgb = cv2.cvtColor(f.to_array(), cv2.COLOR_GRAY2RGB)
            w.write(cam, t, cdr.encode(cdr.IMAGE, cdr.image(rgb, t / 1e9, encoding="rgb8")))
            w.write(cmd, t + 10_000_000, cdr.encode(cdr.TWIST, cdr.twist(0.1, 0.0, -0.05)))
            w.write(odo, t + 20_000_000, cdr.encode(cdr.ODOMETRY, cdr.odometry(t / 1e9, i, 0, 0)))
    out = tmp_path / "robot.mcap"
    opts = ImportOptions(
        image_topic="/camera/image_raw", calibration=cal, desired=tmp_path / "taught.png"
    )
    r = import_ros2(tmp_path / "bag", out, opts)
    assert r["robot"] == "robot" and r["notes"] == []
    assert r["topics"] == {"/camera/image_raw": "image", "/cmd_vel": "cmd", "/odom": "odom"}
    back = read_recording(out).messages
    got = [decode(m.payload, ImageMsg) for m in back if m.key == "episervo/robot/camera/image"]
    assert [g.seq for g in got] == [0, 1, 2]
    assert all(bytes(g.data) == bytes(f.data) for g, f in zip(got, frames))  # gray again
    cmds = [decode(m.payload, TwistMsg) for m in back if m.key.endswith("/base/cmd_vel")]
    assert [(c.seq, c.vx, c.omega) for c in cmds] == [(i, 0.1, -0.05) for i in range(3)]
    again = rerun(out)
    assert again["frames"] == again["compared"] == 3, again
