"""MCAP recordings: round trip, crash (SIGKILL) tolerance, truncated/empty/foreign files."""

import os
import signal
import subprocess
import sys
import time

import cv2
import msgpack
import numpy as np
import pytest

from conftest import free_endpoint, odometry, wait_for
from episervo.messages import ImageMsg, TwistMsg
from episervo.recording import (
    CHUNK_BYTES,
    McapRecorder,
    RecordingError,
    read_recording,
    recording_info,
)


def write_session(path, n=50):
    r = McapRecorder(path)
    img = np.zeros((64, 64), np.uint8)
    for i in range(n):
        r.write(
            "episervo/t/base/cmd_vel",
            TwistMsg(i * 0.1, i, 0.1, 0, 0).encode(),
            1_000_000_000 + i * 100_000_000,
        )
        r.write(
            "episervo/t/camera/image",
            ImageMsg.from_array(img, i * 0.1, i).encode(),
            1_000_000_000 + i * 100_000_000 + 1,
        )
    r.close()
    return r


def test_round_trip_and_info(tmp_path):
    p = tmp_path / "s.mcap"
    rec = write_session(p)
    res = read_recording(p)
    assert res.complete and len(res.messages) == 100
    key, schema, log_t, pub_t, data = res.messages[0]
    assert schema == "episervo.Twist" and TwistMsg.decode(data).seq == 0
    assert pub_t == 0 and log_t == 1_000_000_000  # publish = stamp, log = receive
    info = recording_info(p)
    assert info["channels"]["episervo/t/base/cmd_vel"]["count"] == 50
    assert info["channels"]["episervo/t/camera/image"]["rate_hz"] == pytest.approx(10.0)
    assert rec.counts == {"episervo/t/base/cmd_vel": 50, "episervo/t/camera/image": 50}


def test_truncated_file_reads_up_to_the_cut(tmp_path):
    p = tmp_path / "s.mcap"
    write_session(p, n=400)
    data = p.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    res = read_recording(cut)
    assert not res.complete and "truncated" in res.truncated_reason
    assert 0 < len(res.messages) < 800
    seqs = [msgpack.unpackb(m[4])["seq"] for m in res.messages if m[1] == "episervo.Twist"]
    assert seqs == list(range(len(seqs)))  # a clean prefix, nothing garbled
    assert recording_info(cut)["complete"] is False


@pytest.mark.parametrize(
    "content,why", [(b"", "empty file"), (b"hello world, not mcap", "not an MCAP file")]
)
def test_empty_and_foreign_files(tmp_path, content, why):
    p = tmp_path / "x.mcap"
    p.write_bytes(content)
    with pytest.raises(RecordingError, match=why):
        read_recording(p)
    with pytest.raises(RecordingError, match="cannot open"):
        read_recording(tmp_path / "missing.mcap")


def test_unknown_schema_is_kept_and_reported(tmp_path):
    p = tmp_path / "u.mcap"
    r = McapRecorder(p)
    r.write("episervo/t/other", msgpack.packb({"schema": "acme.Widget", "v": 3, "x": 1}), 5)
    r.write("episervo/t/raw", b"\x00\x01 not msgpack", 6)
    r.close()
    info = recording_info(p)
    assert info["unknown_schemas"] == ["acme.Widget"]
    assert info["channels"]["episervo/t/raw"]["schema"] == ""
    assert info["messages"] == 2


WRITER = r"""
import sys
from episervo.recording import McapRecorder
from episervo.messages import TwistMsg
r = McapRecorder(sys.argv[1])
side = open(sys.argv[2], "w")
i = 0
while True:
    r.write("episervo/t/base/cmd_vel", TwistMsg(i * 0.01, i, 0.0, 0.0, 0.0).encode(), i + 1)
    side.write(f"{i}\n"); side.flush()
    i += 1
"""


@pytest.mark.multiprocess
def test_sigkill_loses_at_most_the_open_chunk(tmp_path):
    p, side = tmp_path / "k.mcap", tmp_path / "written.txt"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(p), str(side)])
    try:
        # wait until a few (zstd) chunks are on disk
        assert wait_for(lambda: p.exists() and p.stat().st_size > 3 * CHUNK_BYTES // 10, 30)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    # the writer logs message i to the side file just after handing it to the recorder, so
    # between side and side + 1 messages had been written when the kill came
    side_count = int(side.read_text().split()[-1]) + 1
    res = read_recording(p)
    got = [msgpack.unpackb(m[4])["seq"] for m in res.messages]
    assert not res.complete and got == list(range(len(got)))
    per_chunk = CHUNK_BYTES // len(TwistMsg(0.0, 0, 0.0, 0.0, 0.0).encode()) + 1
    assert len(got) <= side_count + 1
    assert side_count - len(got) <= per_chunk, (side_count, len(got), per_chunk)
    assert os.path.getsize(p) > 0


def replay_into_subscriber(path, n, rate):
    """Replay ``path`` over a loopback router into a subscriber; (receive times, stamps)."""
    import threading

    from conftest import client, free_endpoint, router
    from episervo.runtime import ZenohOptions
    from episervo_services.replay import replay

    ep = free_endpoint()
    got, done = [], threading.Event()
    with router(ep), client(ep, robot="g") as sub:

        def cb(m):
            got.append((sub.received_at(), m.stamp))
            if len(got) == n:
                done.set()

        sub.subscribe("episervo/g/**", TwistMsg, cb)
        # a new replayer session may publish before it has learnt the subscriber: retry
        # (bounded) until one complete pass arrives
        for _ in range(3):
            got.clear()
            t0 = time.perf_counter()
            res = replay(str(path), ZenohOptions(connect=(ep,)), rate=rate)
            elapsed = time.perf_counter() - t0
            if done.wait(5):
                break
    return res, got, elapsed


def gap_file(tmp_path, n=150):
    rng = np.random.default_rng(0)
    p = tmp_path / "g.mcap"
    r = McapRecorder(p)
    t = 0
    for i in range(n):
        t += int(rng.uniform(2e6, 30e6))  # gaps of 2 to 30 ms
        r.write("episervo/g/test/twist", TwistMsg(t / 1e9, i, 0.0, 0.0, 0.0).encode(), t)
    r.close()
    return p, t / 1e9


@pytest.mark.multiprocess
def test_replay_delivers_everything_in_order_with_the_original_pacing(tmp_path):
    p, span = gap_file(tmp_path)
    res, got, elapsed = replay_into_subscriber(p, 150, rate=1.0)
    assert res["messages"] == 150 and len(got) == 150
    stamps = [g[1] for g in got]
    assert stamps == sorted(stamps)
    # paced by the recording: never faster than the recorded span (a bound load cannot break;
    # the gap precision itself is measured by benchmarks/bench_replay.py)
    first = sorted(stamps)[0]
    assert elapsed >= (span - first) * 0.999


@pytest.mark.multiprocess
def test_replay_as_fast_as_possible_drops_nothing(tmp_path):
    p, _ = gap_file(tmp_path, n=2000)
    res, got, _ = replay_into_subscriber(p, 2000, rate=0.0)
    assert res["messages"] == 2000 and len(got) == 2000


def robot_session(path, frames: int = 6, robot: str = "t"):
    """A small recording with every key the view draws, for robot ``robot``: calibration,
    desired image, images with their tracker frames (real pixels of one camera, the pairs a
    pure translation apart), controller states reaching TRANSLATE, commands, odometry, the
    true pose."""
    from episervo.camera import default_camera
    from episervo.messages import (
        CalibrationMsg,
        ControllerStateMsg,
        MatchesMsg,
        PoseMsg,
    )

    cam = default_camera(160, 160)
    rng = np.random.default_rng(3)
    ang = rng.uniform(-np.pi, np.pi, 40)
    P = np.stack([4 * np.cos(ang), 4 * np.sin(ang), rng.uniform(-0.5, 1.0, 40)], 1)
    r = McapRecorder(path)
    k = f"episervo/{robot}"
    t0 = 1_000_000_000
    r.write(f"{k}/camera/calibration", CalibrationMsg.from_camera(cam, 0.0, 0.3).encode(), t0)
    img = rng.integers(0, 255, (160, 160), dtype=np.uint8)
    r.write(f"{k}/tracker/desired", ImageMsg.from_array(img, 0.0, -1).encode(), t0)
    for i in range(frames):
        t, st = t0 + (i + 1) * 400_000_000, 0.4 * (i + 1)
        shift = np.array([0.3 - 0.05 * i, 0.2, 0.0])
        ok = np.isfinite(cam.project(P)).all(1) & np.isfinite(cam.project(P - shift)).all(1)
        d, c = cam.project(P[ok]), cam.project(P[ok] - shift)
        ids = np.arange(len(d), dtype=np.int64)
        phase = "ROTATE" if i < 2 else "TRANSLATE"
        msgs = [
            ("camera/image", ImageMsg.from_array(img, st, i)),
            (
                "tracker/matches",
                MatchesMsg(
                    stamp=st,
                    seq=i,
                    status="OK",
                    reason="",
                    ids=ids,
                    desired_px=d,
                    current_px=c,
                    quality=np.ones(len(d), np.float32),
                    compute_ms=3.0,
                ),
            ),
            (
                "controller/state",
                ControllerStateMsg(
                    stamp=st,
                    seq=i,
                    phase=phase,
                    reason="",
                    xi=1e-4,
                    s=20.0,
                    n_pairs=len(d),
                    vx=0.1,
                    vy=0.0,
                    omega=0.0,
                ),
            ),
            ("base/cmd_vel", TwistMsg(st, i, 0.1, 0.0, 0.0)),
            (
                "base/odom",
                odometry(st, i, x=-shift[0], y=-shift[1], vx=0.1),
            ),
            ("sim/pose", PoseMsg(st, i, -shift[0], -shift[1], 0.0)),
        ]
        for n, (key, m) in enumerate(msgs):
            r.write(f"{k}/{key}", m.encode(), t + n)
    r.close()


def check_foxglove_file(path) -> dict[str, int]:
    """Every message of an exported file valid against its channel's schema: a Foxglove
    schema is byte-for-byte the one the SDK ships and every message parses with it (protobuf,
    decoded by google.protobuf, not the SDK); a JSON channel's messages validate against its
    JSON Schema. Returns the messages checked per schema name."""
    import json

    import jsonschema
    from foxglove import messages as fgm
    from mcap.reader import make_reader

    from foxglove_client import protobuf_class

    checked: dict[str, int] = {}
    classes: dict[str, object] = {}
    with open(path, "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages():
            if schema.encoding == "protobuf":
                assert ch.message_encoding == "protobuf"
                shipped = getattr(fgm, schema.name.split(".", 1)[1]).get_schema()
                assert schema.data == shipped.data, schema.name
                if schema.name not in classes:
                    classes[schema.name] = protobuf_class(schema.name, schema.data)
                m = classes[schema.name].FromString(msg.data)
                assert m.ListFields(), schema.name
            else:
                assert (schema.encoding, ch.message_encoding) == ("jsonschema", "json")
                js = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(js)
                jsonschema.validate(json.loads(msg.data), js, jsonschema.Draft202012Validator)
            checked[schema.name] = checked.get(schema.name, 0) + 1
    return checked


def test_foxglove_export_has_the_live_views_channels_valid_against_the_sdks_schemas(tmp_path):
    from foxglove_client import protobuf_class
    from mcap.reader import make_reader

    from episervo.foxglove import export_foxglove

    p = tmp_path / "s.mcap"
    robot_session(p)
    r = export_foxglove(p, tmp_path / "fox.mcap")
    assert r["skipped"] == 0 and r["source_complete"]
    checked = check_foxglove_file(tmp_path / "fox.mcap")
    assert checked["foxglove.CompressedImage"] == 6 + 1  # the images and the desired one
    assert checked["foxglove.ImageAnnotations"] == 6
    assert checked["foxglove.FrameTransforms"] == 6
    assert checked["foxglove.SceneUpdate"] >= 2  # once a second of recording, and at the end
    for name in ("Controller", "Tracker", "Command", "Odometry"):
        assert checked[f"episervo.view.{name}"] == 6
    assert r["channels"]["/t/camera/image"] == 6
    # what the annotations hold: features, pair lines and bi-conics always; the epipoles
    # (two circles) once the controller has said TRANSLATE (frame 2's state comes after
    # frame 2's matches, so frame 3 is the first drawn with them)
    with open(tmp_path / "fox.mcap", "rb") as f:
        ann = [
            (s.data, m.data)
            for s, c, m in make_reader(f).iter_messages(topics=["/t/camera/annotations"])
        ]
    cls = protobuf_class("foxglove.ImageAnnotations", ann[0][0])
    circles = [len(cls.FromString(d).circles) for _, d in ann]
    assert circles == [0, 0, 0, 2, 2, 2]
    first = cls.FromString(ann[0][1])
    assert len(first.points) >= 3 + 10  # points, lines and at least ten bi-conic pieces


def test_every_exported_message_is_valid_against_its_channel_schema(tmp_path):
    """Every episervo message type (wire samples: NaN, optional fields left out, arrays,
    images), exported as JSON on its key, validates against the JSON Schema its channel
    carries; images become foxglove.CompressedImage, video frames foxglove.CompressedVideo."""
    from wire_samples import wire_samples

    from episervo.foxglove import export_foxglove
    from episervo.messages import CompressedImageMsg, CompressedVideoMsg

    p = tmp_path / "all.mcap"
    r = McapRecorder(p)
    # a compressed image that decodes (the golden sample's bytes are not a real PNG)
    samples = [m for m in wire_samples() if not isinstance(m, CompressedImageMsg)]
    samples.append(CompressedImageMsg.from_image(samples[0], "png"))
    for i, m in enumerate(samples):
        r.write(f"episervo/t/{m.NAME.lower()}/{i}", m.encode(), 1_000 + i)
    r.close()
    out = export_foxglove(p, tmp_path / "fox.mcap")
    assert out["skipped"] == 0
    checked = check_foxglove_file(tmp_path / "fox.mcap")
    images = [m for m in samples if isinstance(m, (ImageMsg, CompressedImageMsg))]
    videos = [m for m in samples if isinstance(m, CompressedVideoMsg)]
    assert checked.pop("foxglove.CompressedImage") == len(images)
    assert checked.pop("foxglove.CompressedVideo") == len(videos) == 1  # passed through
    own = {n for n in checked if n.startswith("episervo.") and ".view." not in n}
    assert own == {m.SCHEMA for m in samples if m not in images + videos}


def test_export_refuses_to_overwrite_without_force(tmp_path, capsys):
    from episervo.cli.main import main

    p = tmp_path / "s.mcap"
    write_session(p, n=3)
    out = tmp_path / "fox.mcap"
    out.write_bytes(b"keep me")
    assert main(["export", "foxglove", str(p), str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_bytes() == b"keep me"
    assert main(["export", "foxglove", str(p), str(out), "--force", "--images", "png"]) == 0
    assert check_foxglove_file(out)["foxglove.CompressedImage"] == 3


def test_split_recording_starts_a_new_complete_file_each_period(tmp_path):
    from episervo.recording import SplitRecorder, recording_info

    rec = SplitRecorder(tmp_path / "s.mcap", split_s=1.0, chunk_bytes=4096)
    t0 = 1_000_000_000_000
    n = 350  # 3.5 s of messages, one every 10 ms
    for i in range(n):
        rec.write(
            "episervo/s/base/cmd_vel",
            TwistMsg(i * 0.01, i, 0.0, 0.0, 0.0).encode(),
            t0 + i * 10_000_000,
        )
    rec.close()
    assert [p.name for p in rec.paths] == ["s.mcap", "s_001.mcap", "s_002.mcap", "s_003.mcap"]
    assert rec.counts == {"episervo/s/base/cmd_vel": n}
    seqs = []
    for p in rec.paths:
        res = read_recording(p)
        assert res.complete, p  # every part closed properly
        times = [m[2] for m in res.messages]
        assert times[-1] - times[0] < 1_000_000_000  # each part spans less than the period
        seqs += [TwistMsg.decode(m[4]).seq for m in res.messages]
        assert recording_info(p)["messages"] == len(res.messages)
    assert seqs == list(range(n))  # nothing lost or repeated across parts
    assert [len(read_recording(p).messages) for p in rec.paths] == [100, 100, 100, 50]


def test_recorder_rejects_a_bad_split_duration(capsys):
    from episervo_services.recorder import parser

    for bad in ("0", "-1", "nan", "soon"):
        with pytest.raises(SystemExit):
            parser().parse_args(["--split-duration", bad])
        assert "split-duration" in capsys.readouterr().err


def test_frame_latencies_from_receive_times():
    from episervo.messages import ControllerStateMsg, MatchesMsg
    from episervo.report import frame_latencies

    img = ImageMsg.from_array(np.zeros((4, 4), np.uint8), 0.0, 0)
    msgs = []
    for seq in range(5):
        t = 1_000_000_000 + seq * 33_000_000  # ns
        im = ImageMsg(
            stamp=0.0,
            seq=seq,
            width=4,
            height=4,
            encoding="mono8",
            data=img.data,
        ).encode()
        ma = MatchesMsg(
            stamp=0.0,
            seq=seq,
            status="OK",
            reason="",
            ids=np.arange(3),
            desired_px=np.ones((3, 2)),
            current_px=np.ones((3, 2)),
            quality=np.ones(3, np.float32),
            compute_ms=4.0,
        ).encode()
        st = ControllerStateMsg(
            stamp=0.0,
            seq=seq,
            phase="ROTATE",
            reason="",
            xi=0.1,
            s=1.0,
            n_pairs=3,
            vx=0,
            vy=0,
            omega=0.1,
            compute_ms=0.5,
        ).encode()
        msgs += [
            ("episervo/r/camera/image", ImageMsg.SCHEMA, t, 0, im),
            ("episervo/r/tracker/matches", MatchesMsg.SCHEMA, t + 5_000_000, 0, ma),
            (
                "episervo/r/base/cmd_vel",
                TwistMsg.SCHEMA,
                t + 6_500_000,
                0,
                TwistMsg(0.0, seq, 0.0, 0.0, 0.1).encode(),
            ),
            ("episervo/r/controller/state", ControllerStateMsg.SCHEMA, t + 6_600_000, 0, st),
        ]
    # the desired image (seq -1) and a command with no frame are not frames
    msgs.append(
        (
            "episervo/r/tracker/desired",
            ImageMsg.SCHEMA,
            0,
            0,
            ImageMsg(
                stamp=0.0,
                seq=-1,
                width=4,
                height=4,
                encoding="mono8",
                data=img.data,
            ).encode(),
        )
    )
    msgs.append(
        (
            "episervo/r/base/cmd_vel",
            TwistMsg.SCHEMA,
            0,
            0,
            TwistMsg(0.0, 99, 0.0, 0.0, 0.0).encode(),
        )
    )
    lat = frame_latencies(msgs)
    assert list(lat["seq"]) == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(lat["tracker_ms"], 5.0)
    np.testing.assert_allclose(lat["controller_ms"], 1.5)
    np.testing.assert_allclose(lat["total_ms"], 6.5)
    np.testing.assert_allclose(lat["tracker_compute_ms"], 4.0)
    np.testing.assert_allclose(lat["t"], np.arange(5) * 0.033)


@pytest.mark.multiprocess
def test_replay_withholds_command_keys_unless_allowed(tmp_path):
    """A replay into a live system must not drive the robot: base/cmd_vel, base/estop and
    tracker/teach are not published by default (a subscriber counts them)."""
    from conftest import (
        client,
        count_commands,
        free_endpoint,
        routed,
        router,
        write_command_recording,
    )
    from episervo.runtime import Node, ZenohOptions
    from episervo_services.replay import ReplayRefused, replay

    p = tmp_path / "cmds.mcap"
    write_command_recording(p, "rp")
    ep = free_endpoint()
    with router(ep), client(ep, robot="rp") as sub:
        got = count_commands(sub, "rp")
        assert routed(ep, ["episervo/rp/base/odom"])
        res = replay(str(p), ZenohOptions(connect=(ep,), robot="rp"), rate=0)
        assert wait_for(lambda: got.get("base/odom", 0) == 20, 10), got
        assert res["withheld_commands"] == 60 and res["messages"] == 20
        assert sum(v for k, v in got.items() if k != "base/odom") == 0, got
        # allowed, but a base is live on that robot: refused
        with Node("base", ZenohOptions(connect=(ep,), robot="rp")) as base:
            base.status = lambda: {"safety": {}}
            with pytest.raises(ReplayRefused, match="live base"):
                replay(str(p), ZenohOptions(connect=(ep,), robot="rp"), rate=0, allow_commands=True)
        assert sum(v for k, v in got.items() if k != "base/odom") == 0, got


@pytest.mark.multiprocess
def test_record_keeps_an_existing_file_and_needs_a_router(tmp_path):
    from episervo.errors import ConfigError, RouterUnreachable
    from episervo.runtime import ZenohOptions
    from episervo_services.recorder import RecorderNode

    p = tmp_path / "session.mcap"
    p.write_bytes(b"precious")
    with pytest.raises(ConfigError, match="exists"):
        RecorderNode(ZenohOptions(), output=str(p))
    assert p.read_bytes() == b"precious"
    nowhere = ZenohOptions(connect=(free_endpoint(),))
    with pytest.raises(RouterUnreachable, match="no router"):
        with RecorderNode(nowhere, output=str(tmp_path / "new.mcap"), router_timeout_s=1.0):
            pass
    assert not (tmp_path / "new.mcap").exists()  # no empty file left behind


@pytest.mark.multiprocess
def test_damaged_recordings_give_one_line_and_verify_names_the_damaged_chunks(tmp_path):
    """Ten kinds of damage: no traceback from any reader command; --verify names every
    damaged chunk; recover keeps every message of the intact chunks."""
    import subprocess
    import sys

    from episervo.recording import read_recording, recover_recording

    good = tmp_path / "good.mcap"
    r = McapRecorder(good)
    from episervo.messages import ImageMsg

    rng = np.random.default_rng(0)
    for i in range(60):  # 16 KB of noise per image (it does not compress): 4+ chunks
        img = rng.integers(0, 256, (128, 128), dtype=np.uint8)
        r.write("episervo/f/camera/image", ImageMsg.from_array(img, i * 0.1, i).encode(), i + 1)
        r.write("episervo/f/base/cmd_vel", TwistMsg(i * 0.1, i, 0.1, 0, 0).encode(), i + 1)
    r.close()
    data = good.read_bytes()
    n = len(data)
    ref = read_recording(good)
    assert ref.complete and len(ref.messages) == 120

    def flipped(lo, hi):
        d = bytearray(data)
        for k in range(lo, hi):
            d[k] ^= 0x5A
        return bytes(d)

    cases = {
        "truncated_half": data[: n // 2],
        "truncated_tail": data[:-20],
        "chunk_early": flipped(200, 260),
        "chunk_middle": flipped(n // 2, n // 2 + 64),
        "chunk_late": flipped(int(n * 0.7), int(n * 0.7) + 32),
        "summary": flipped(n - 600, n - 500),
        "footer": flipped(n - 30, n - 10),
        "magic": flipped(0, 8),
        "empty": b"",
        "garbage": bytes(range(256)) * 20,
    }
    for name, blob in cases.items():
        p = tmp_path / f"{name}.mcap"
        p.write_bytes(blob)
        for args in (["info", str(p)], ["info", "--verify", str(p)]):
            cp = subprocess.run(
                [sys.executable, "-m", "episervo.cli", *args],
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert "Traceback" not in cp.stderr, (name, args, cp.stderr[-800:])
        if name in ("magic", "empty", "garbage"):
            assert cp.returncode == 1 and "error" in cp.stderr, (name, cp.stderr)
            continue
        res = read_recording(p)
        got = {(m[0], m[4]) for m in res.messages}
        assert got <= {(m[0], m[4]) for m in ref.messages}, name  # nothing invented
        if name.startswith("chunk"):
            assert res.damaged_chunks and cp.returncode == 1, name
            assert "DAMAGED chunk" in cp.stdout, (name, cp.stdout)
            lost = 120 - len(res.messages)
            assert 0 < lost <= 40, (name, lost)  # only the damaged chunk's messages
        out = tmp_path / f"{name}.recovered.mcap"
        rec = recover_recording(p, out)
        back = read_recording(out)
        assert back.complete and rec["messages"] == len(res.messages) == len(back.messages)
    d = tmp_path / "a_dir.mcap"
    d.mkdir()
    cp = subprocess.run(
        [sys.executable, "-m", "episervo.cli", "info", str(d)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert cp.returncode == 1 and "is a directory" in cp.stderr and "Traceback" not in cp.stderr


def test_info_from_the_summary_agrees_with_reading_every_message(tmp_path):
    """A cleanly closed file is described from its summary (verified False) with the same
    counts, rates and duration as a full read; a damaged summary is not trusted."""
    p = tmp_path / "s.mcap"
    write_session(p, n=80)
    quick, full = recording_info(p), recording_info(p, verify=True)
    assert quick["verified"] is False and full["verified"] is True
    for k in ("messages", "duration_s", "complete", "unknown_schemas"):
        assert quick[k] == pytest.approx(full[k]) if k == "duration_s" else quick[k] == full[k]
    assert quick["channels"].keys() == full["channels"].keys()
    for key, c in full["channels"].items():
        q = quick["channels"][key]
        assert q["schema"] == c["schema"] and q["count"] == c["count"], key
        assert q["rate_hz"] == pytest.approx(c["rate_hz"]), key
    data = bytearray(p.read_bytes())
    for k in range(len(data) - 300, len(data) - 250):  # inside the summary section
        data[k] ^= 0x5A
    bad = tmp_path / "bad-summary.mcap"
    bad.write_bytes(bytes(data))
    info = recording_info(bad)
    assert info["verified"] is True  # the summary failed its CRC: every chunk was read
    assert info["messages"] == full["messages"]


def test_images_kept_as_png_or_jpeg_and_at_most_a_rate(tmp_path):
    """PNG gives the images back exactly, JPEG closely; readers see episervo.Image again;
    --image-rate keeps at most that many camera frames a second and every desired image;
    recover copies the compressed frames as they are."""
    from episervo.messages import CompressedImageMsg
    from episervo.recording import ImagePolicy, recover_recording

    rng = np.random.default_rng(3)
    base = cv2.GaussianBlur(rng.integers(0, 256, (96, 128), dtype=np.uint8), (0, 0), 2)
    frames = [np.roll(base, k, axis=1) for k in range(20)]
    for fmt in ("png", "jpeg"):
        p = tmp_path / f"{fmt}.mcap"
        r = McapRecorder(p, images=ImagePolicy(fmt, 90))
        for i, f in enumerate(frames):  # 20 frames at 30 Hz
            t = 1_000_000_000 + i * 33_333_333
            r.write("episervo/t/camera/image", ImageMsg.from_array(f, i / 30, i).encode(), t)
            r.write("episervo/t/base/cmd_vel", TwistMsg(i / 30, i, 0.1, 0, 0).encode(), t + 1)
        r.close()
        stored = read_recording(p, decode_images=False)
        assert {m[1] for m in stored.messages} == {CompressedImageMsg.SCHEMA, "episervo.Twist"}
        res = read_recording(p)
        imgs = [ImageMsg.decode(m[4]) for m in res.messages if m[1] == "episervo.Image"]
        assert [m.seq for m in imgs] == list(range(20))
        err = max(np.abs(m.to_array().astype(int) - f).max() for m, f in zip(imgs, frames))
        assert err == 0 if fmt == "png" else 0 < err < 40, (fmt, err)
        assert recording_info(p)["channels"]["episervo/t/camera/image"]["count"] == 20
        back = tmp_path / f"{fmt}.recovered.mcap"
        recover_recording(p, back)
        assert read_recording(back, decode_images=False).messages == stored.messages
    p = tmp_path / "rate.mcap"
    pol = ImagePolicy("raw", max_rate_hz=10.0)
    r = McapRecorder(p, images=pol)
    for i, f in enumerate(frames):
        t = 1_000_000_000 + i * 33_333_333
        r.write("episervo/t/camera/image", ImageMsg.from_array(f, i / 30, i).encode(), t)
        r.write("episervo/t/tracker/desired", ImageMsg.from_array(f, 0.0, -1).encode(), t + 1)
    r.close()
    res = read_recording(p)
    kept = [ImageMsg.decode(m[4]).seq for m in res.messages if m[0].endswith("camera/image")]
    assert kept == [0, 3, 6, 9, 12, 15, 18] and pol.skipped == 13  # 100 ms apart at most
    assert sum(m[0].endswith("tracker/desired") for m in res.messages) == 20
    with pytest.raises(ValueError, match="image format"):
        ImagePolicy("gif")


def test_info_states_each_keys_clock(tmp_path):
    """Lockstep stamps are simulated time, a host's are its wall clock: the recording says
    which key uses which, from its summary and from a full read alike."""
    p = tmp_path / "c.mcap"
    r = McapRecorder(p)
    for i in range(5):
        r.write("episervo/t/base/odom", TwistMsg(i / 30, i, 0, 0, 0).encode(), 10 + i)
        r.write("episervo/t/tracker/desired", TwistMsg(1.8e9 + i, i, 0, 0, 0).encode(), 20 + i)
    r.close()
    for info in (recording_info(p), recording_info(p, verify=True)):
        ch = info["channels"]
        assert ch["episervo/t/base/odom"]["clock"] == "simulated"
        assert ch["episervo/t/tracker/desired"]["clock"] == "epoch"
        assert info["clocks"].startswith("mixed: ") and "simulated on base/odom" in info["clocks"]
    one = tmp_path / "one.mcap"
    r = McapRecorder(one)
    r.write("episervo/t/base/odom", TwistMsg(1.8e9, 0, 0, 0, 0).encode(), 10)
    r.close()
    assert recording_info(one)["clocks"] == "epoch"


def moving_frames(n: int, size: int = 128):
    """Frames of a textured scene panning one pixel a frame (what a turning camera sees)."""
    import cv2

    rng = np.random.default_rng(7)
    base = cv2.GaussianBlur(rng.integers(0, 255, (size, 2 * size), dtype=np.uint8), (5, 5), 1.5)
    return [
        ImageMsg.from_array(np.ascontiguousarray(base[:, i : i + size]), i / 30, i)
        for i in range(n)
    ]


def test_h264_recording_reads_back_every_frame_close_to_the_camera_and_small(tmp_path):
    from episervo.recording import ImagePolicy

    frames = moving_frames(75)
    sizes = {}
    for fmt in ("jpeg", "h264"):
        p = tmp_path / f"{fmt}.mcap"
        r = McapRecorder(p, images=ImagePolicy(fmt, quality=80))
        for i, f in enumerate(frames):
            r.write("episervo/t/camera/image", f.encode(), 1_000 + i)
        r.write("episervo/t/tracker/desired", frames[0].encode(), 5_000)
        r.close()
        sizes[fmt] = p.stat().st_size
    res = read_recording(tmp_path / "h264.mcap")
    assert res.complete and res.undecodable_images == 0
    got = [ImageMsg.decode(d) for k, s, *_, d in res.messages if k.endswith("camera/image")]
    assert [g.seq for g in got] == list(range(75))
    err = [np.abs(g.to_array().astype(int) - f.to_array()).mean() for g, f in zip(got, frames)]
    assert max(err) < 4.0, max(err)  # grey levels, of 255
    # the desired image is kept losslessly (PNG), not in the video stream
    (desired,) = [ImageMsg.decode(d) for k, s, *_, d in res.messages if k.endswith("desired")]
    assert np.array_equal(desired.to_array(), frames[0].to_array())
    assert sizes["h264"] < sizes["jpeg"] / 3, sizes


def test_each_split_part_of_an_h264_recording_decodes_alone(tmp_path):
    from episervo.recording import ImagePolicy, SplitRecorder

    frames = moving_frames(90)
    rec = SplitRecorder(tmp_path / "v.mcap", split_s=1.0, images=ImagePolicy("h264"))
    for i, f in enumerate(frames):  # 20 frames a second: parts of 20 frames
        rec.write("episervo/t/camera/image", f.encode(), 1_000_000_000 + i * 50_000_000)
    rec.close()
    assert len(rec.paths) >= 4
    seqs = []
    for part in rec.paths:
        res = read_recording(part)
        assert res.undecodable_images == 0, part
        seqs += [ImageMsg.decode(d).seq for *_, d in res.messages]
    assert seqs == list(range(90))


def test_a_video_frame_without_its_predecessors_is_counted_not_shown(tmp_path):
    """A lost frame (a damaged chunk) stops decoding until the next keyframe: the frames in
    between are counted as undecodable, not given as corrupted images."""
    from episervo.messages import CompressedVideoMsg
    from episervo.video import VideoEncoder

    enc = VideoEncoder(keyframe_every=10)
    msgs = [enc.encode(f) for f in moving_frames(25)]
    p = tmp_path / "gap.mcap"
    r = McapRecorder(p)
    for m in msgs[:3] + msgs[4:]:  # frame 3 lost
        r.write("episervo/t/camera/image", m.encode(), 1_000 + m.seq)
    r.close()
    res = read_recording(p)
    assert [ImageMsg.decode(d).seq for *_, d in res.messages] == [0, 1, 2, *range(10, 25)]
    assert res.undecodable_images == 6  # frames 4-9, until the keyframe at 10
    assert all(isinstance(m, CompressedVideoMsg) for m in msgs) and msgs[10].keyframe


def test_seq_gaps_are_losses_only_on_keys_that_number_every_message():
    """A gap in the camera's seq is a lost image; a gap in the tracker's (it answers frames
    with their seq) may be a frame it passed over: counted apart. A frame again shortly
    behind the newest (a pipelined lockstep retry) is neither a gap nor a new start; one far
    behind is a restarted publisher, counted from there."""
    from episervo.messages import MatchesMsg
    from episervo.recording.gaps import SeqGaps

    g = SeqGaps()
    img = np.zeros((4, 4), np.uint8)
    # 3 and 4 lost; 5 again (a retry); 9 skipped and sent later (a pipelined retry fills
    # its gap); a restart from 2 after 13, then 4 lost
    for seq in (1, 2, 5, 6, 5, 7, 8, 10, 9, 11, 12, 13, 2, 3, 5):
        g.add("episervo/r/camera/image", ImageMsg.from_array(img, 0.0, seq).encode())
    e = np.zeros((0, 2))
    for seq in (1, 4):
        m = MatchesMsg(
            stamp=0.0,
            seq=seq,
            status="OK",
            reason="",
            ids=np.zeros(0, np.int64),
            desired_px=e,
            current_px=e,
            quality=np.zeros(0, np.float32),
        )
        g.add("episervo/r/tracker/matches", m.encode())
    assert g.missed == {"episervo/r/camera/image": 3}
    assert g.answer_gaps == {"episervo/r/tracker/matches": 2}


def test_an_export_of_a_repeat_draws_the_route_and_marks_the_key_being_servoed_to(tmp_path):
    """`export foxglove --route ROUTE` of a recording with the route node's states: the
    scene holds the route's keys (an arrow at each pose, a line through them), those behind
    the current key green, the current one yellow and larger, those ahead grey; the route
    channel has a row per state, valid against its schema."""
    from foxglove_client import protobuf_class
    from mcap.reader import make_reader

    from episervo.camera import default_camera
    from episervo.foxglove import ViewOptions, export_foxglove
    from episervo.messages import RouteStateMsg
    from episervo.route.folder import Route, RouteKey, key_poses, save_route

    cam = default_camera(64, 64)
    poses = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.5), (1.5, 1.0, 1.5)]
    keys = [
        RouteKey(image=f"key_{i}.png", t_s=i, pose_odom=p, chosen="x") for i, p in enumerate(poses)
    ]
    route = Route(name="r", keys=keys, camera=cam, images=[np.zeros((64, 64), np.uint8)] * 3)
    save_route(route, tmp_path / "route")
    assert key_poses(tmp_path / "route") == tuple(poses)
    p = tmp_path / "rep.mcap"
    r = McapRecorder(p)
    for i in range(4):
        t = 1_000_000_000 + i * 600_000_000
        r.write("episervo/t/base/odom", odometry(0.4 * i, i).encode(), t)
        state = RouteStateMsg(
            stamp=0.6 * i,
            route="r",
            key=min(i, 1),
            keys_total=3,
            phase="EN_ROUTE",
            desired_stamp=0.0,
            switches=min(i, 1),
            reason="within reach" if i else "",
        )
        r.write("episervo/t/route/state", state.encode(), t + 1)
    r.close()
    out = export_foxglove(
        p, tmp_path / "fox.mcap", ViewOptions(route_keys=key_poses(tmp_path / "route"))
    )
    assert out["skipped"] == 0
    checked = check_foxglove_file(tmp_path / "fox.mcap")
    assert checked["episervo.view.Route"] == 4
    with open(tmp_path / "fox.mcap", "rb") as f:
        scenes = [(s.data, m.data) for s, c, m in make_reader(f).iter_messages(topics=["/t/scene"])]
    cls = protobuf_class("foxglove.SceneUpdate", scenes[-1][0])
    ent = {e.id: e for e in cls.FromString(scenes[-1][1]).entities}["t/route"]
    assert [(a.pose.position.x, a.pose.position.y) for a in ent.arrows] == [p[:2] for p in poses]
    assert len(ent.lines) == 1 and len(ent.lines[0].points) == 3

    def rgb(c):
        return (round(c.r, 3), round(c.g, 3), round(c.b, 3))

    green, yellow, grey = (0.2, 0.9, 0.3), (1.0, 0.85, 0.1), (0.8, 0.8, 0.8)  # primitives.py
    assert [rgb(a.color) for a in ent.arrows] == [green, yellow, grey]
    assert ent.arrows[1].shaft_length > ent.arrows[0].shaft_length
