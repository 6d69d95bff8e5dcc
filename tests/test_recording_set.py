"""Split recordings read as one: info, replay, report and export take the folder, the first
part or several parts (episervo.recording.parts)."""

import json
import threading

import numpy as np
import pytest

from conftest import client, free_endpoint, routed, router, wait_for
from episervo.cli.main import main
from episervo.messages import ImageMsg, PoseMsg, TwistMsg
from episervo.recording import McapRecorder, RecordingError, SplitRecorder, read_recording
from episervo.recording.parts import iter_parts, recording_parts, set_info

N = 12  # images of 640 x 640 noise: 410 KB each, a chunk each, about 3 to a 1 MB part


def record_split(tmp_path, ep: str):
    """A real split recording: the recorder node (--split-size 1 MB) writing what a
    publisher sends through a router; returns the recorder's parts."""
    from episervo.runtime import ZenohOptions
    from episervo_services.recorder import RecorderNode

    out = tmp_path / "run" / "session.mcap"
    rng = np.random.default_rng(1)
    rec = RecorderNode(
        ZenohOptions(connect=(ep,), robot="t"), threading.Event(), output=str(out), split_mb=1.0
    )
    with rec:
        with client(ep, robot="t", name="publisher") as pub_node:
            img = pub_node.publisher("episervo/t/camera/image", block=True)
            pose = pub_node.publisher("episervo/t/sim/pose", block=True)
            assert pub_node.wait_matched([img, pose], 20.0)
            for i in range(N):
                frame = rng.integers(0, 256, (640, 640), dtype=np.uint8)
                img.put(ImageMsg.from_array(frame, i * 0.1, i))
                pose.put(PoseMsg(i * 0.1, i, 0.1 * i, 0.0, 0.0))
        assert wait_for(lambda: rec.counters.get("received") >= 2 * N, 60.0)
    return list(rec.rec.paths)


@pytest.mark.multiprocess
def test_a_real_split_recording_is_one_recording_for_info_and_replay(tmp_path, capsys):
    ep = free_endpoint()
    with router(ep):
        parts = record_split(tmp_path, ep)
        assert len(parts) >= 3, parts
        folder = parts[0].parent
        # the folder, the first part, the parts in any order: the same ordered parts
        assert recording_parts(folder) == parts
        assert recording_parts(parts[0]) == parts
        assert recording_parts([str(p) for p in reversed(parts)]) == [p.resolve() for p in parts]
        assert recording_parts(parts[1]) == [parts[1]]  # a later part alone is itself

        msgs = read_recording(parts).messages
        assert len(msgs) == 2 * N
        for key, cls in (("episervo/t/camera/image", ImageMsg), ("episervo/t/sim/pose", PoseMsg)):
            seqs = [cls.decode(d).seq for k, _, _, _, d in msgs if k == key]
            assert seqs == list(range(N)), key  # in order across the parts, none twice

        assert main(["info", "--json", str(folder)]) == 0
        info = json.loads(capsys.readouterr().out)
        assert info["parts"] == [str(p) for p in parts]
        assert info["messages"] == 2 * N and info["complete"]
        assert info["channels"]["episervo/t/camera/image"]["count"] == N
        times = [m[2] for m in msgs]
        assert info["duration_s"] == pytest.approx((max(times) - min(times)) / 1e9)
        assert main(["info", "--verify", str(parts[0])]) == 0
        out = capsys.readouterr().out
        assert f"{2 * N} messages" in out and f"{len(parts)} parts" in out

        got: list[str] = []
        done = threading.Event()

        def on(sample):
            got.append(str(sample.key_expr))
            if len(got) >= 2 * N:
                done.set()

        with client(ep, robot="t", name="listener") as sub:
            sub.session.declare_subscriber("episervo/t/**", on)
            assert routed(ep, ("episervo/t/camera/image", "episervo/t/sim/pose"))
            args = ["replay", *map(str, parts), "--connect", ep, "--rate", "0", "--quiet"]
            assert main(args) == 0
            assert done.wait(30.0), (len(got), 2 * N)
        assert "replayed 24 messages" in capsys.readouterr().out
        assert got.count("episervo/t/camera/image") == N


def session_messages(tmp_path):
    from test_recording import robot_session

    one = tmp_path / "one.mcap"
    robot_session(one, frames=12)
    return one, read_recording(one, decode_images=False).messages


def test_report_and_export_of_a_split_set_equal_those_of_the_whole_file(tmp_path, capsys):
    one, msgs = session_messages(tmp_path)
    split = SplitRecorder(tmp_path / "set" / "s.mcap", split_s=1.0)
    for key, _, t, _, data in msgs:
        split.write(key, data, t)
    split.close()
    assert len(split.paths) >= 4
    assert main(["report", str(one), "-o", str(tmp_path / "r1")]) == 0
    assert main(["report", str(tmp_path / "set"), "-o", str(tmp_path / "r2")]) == 0
    a = json.loads((tmp_path / "r1" / "summary.json").read_text())
    b = json.loads((tmp_path / "r2" / "summary.json").read_text())
    assert b.pop("recording").endswith(f"(+{len(split.paths) - 1} parts)")
    a.pop("recording")
    assert a == b
    assert main(["export", "foxglove", str(one), str(tmp_path / "f1.mcap")]) == 0
    assert main(["export", "foxglove", *map(str, split.paths), str(tmp_path / "f2.mcap")]) == 0
    lines = capsys.readouterr().out.splitlines()
    exported = [ln for ln in lines if ln.startswith("wrote ") and ".mcap:" in ln]
    assert exported[0].split(":", 1)[1] == exported[1].split(":", 1)[1]
    whole, parts = set_info([one]), set_info(split.paths)
    assert parts["messages"] == whole["messages"] and parts["duration_s"] == whole["duration_s"]
    for key, c in whole["channels"].items():
        assert parts["channels"][key]["count"] == c["count"], key
        assert parts["channels"][key]["rate_hz"] == pytest.approx(c["rate_hz"]), key


def test_sets_that_are_not_one_recording_are_named(tmp_path):
    d = tmp_path / "d"
    for name in ("a.mcap", "a_001.mcap", "a_003.mcap", "b.mcap"):
        r = McapRecorder(d / name)
        r.write("episervo/t/base/cmd_vel", TwistMsg(0.0, 0, 0.0, 0.0, 0.0).encode(), 1)
        r.close()
    with pytest.raises(RecordingError, match="holds 2 recordings"):
        recording_parts(d)
    with pytest.raises(RecordingError, match="a_002.mcap is missing"):
        recording_parts(d / "a.mcap")
    with pytest.raises(RecordingError, match="not the parts of one"):
        recording_parts([d / "a.mcap", d / "b.mcap"])
    # named parts with a gap are refused as the folder is: never summed as one, complete
    with pytest.raises(
        RecordingError,
        match=r"a_002.mcap is missing between a_001.mcap and a_003.mcap; name a.mcap \.\.\. "
        "a_001.mcap to read the parts before it as one",
    ):
        recording_parts([d / "a_003.mcap", d / "a.mcap"])
    with pytest.raises(RecordingError, match="a_002.mcap is missing between a_001.mcap and"):
        recording_parts([d / "a_001.mcap", d / "a_003.mcap"])
    assert recording_parts([d / "a_001.mcap", d / "a.mcap"]) == [
        (d / "a.mcap").resolve(),
        (d / "a_001.mcap").resolve(),
    ]  # the parts before the gap, named, read as one
    (d / "a_001.mcap").write_bytes(b"not mcap")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        iter_parts([d / "a.mcap", d / "a_001.mcap"])  # every part is checked at once
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordingError, match="is a directory holding no .mcap"):
        recording_parts(tmp_path / "empty")


@pytest.mark.multiprocess
def test_replay_with_router_starts_its_own_router_and_prints_its_endpoint(tmp_path):
    """No router running: ``replay --with-router`` starts one on a free loopback port, says
    where, waits for a subscriber and delivers every message to it."""
    import subprocess
    import sys

    from test_recording import gap_file

    p, _ = gap_file(tmp_path, n=40)
    proc = subprocess.Popen(
        [sys.executable, "-m", "episervo.cli", "replay", str(p), "--with-router", "--rate", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = proc.stdout.readline()
        assert first.startswith("router: tcp/127.0.0.1:"), (first, proc.stderr.read())
        ep = first.split()[1]
        got: list[str] = []
        done = threading.Event()

        def on(sample):
            got.append(str(sample.key_expr))
            if len(got) == 40:
                done.set()

        with client(ep, robot="g", name="listener") as sub:
            sub.session.declare_subscriber("episervo/g/**", on)
            assert done.wait(60.0)
            out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        assert "replayed 40 messages" in out and "Traceback" not in err, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_replay_with_router_refuses_an_endpoint_too(tmp_path, capsys):
    from test_recording import gap_file

    p, _ = gap_file(tmp_path, n=3)
    args = ["replay", str(p), "--with-router", "--connect", "tcp/127.0.0.1:1"]
    assert main(args) == 2
    assert "leave out --connect" in capsys.readouterr().err


def test_info_of_named_parts_with_a_gap_is_refused_in_one_line(tmp_path, capsys):
    d = tmp_path / "d"
    for i, name in enumerate(("a.mcap", "a_001.mcap", "a_002.mcap")):
        r = McapRecorder(d / name)
        r.write("episervo/t/base/cmd_vel", TwistMsg(0.0, i, 0.0, 0.0, 0.0).encode(), i + 1)
        r.close()
    assert main(["info", str(d / "a.mcap"), str(d / "a_002.mcap")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a_001.mcap is not named between a.mcap and a_002.mcap" in err[0]
    (d / "a_001.mcap").unlink()  # a middle part lost
    assert main(["info", str(d / "a.mcap"), str(d / "a_002.mcap")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a_001.mcap is missing between a.mcap and a_002.mcap" in err[0]
    assert main(["info", str(d)]) == 1  # the folder: the same refusal
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a_001.mcap is missing between a.mcap and a_002.mcap" in err[0]
