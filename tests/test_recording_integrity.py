"""A recording's integrity as the tools state it: ``info --verify``'s exit status, and
the recorder's account of every image it missed."""

import json
import threading

import numpy as np
import pytest

from conftest import free_endpoint, router, wait_for
from episervo.cli.main import main
from episervo.messages import ImageMsg
from test_recording import write_session


def test_info_verify_exits_1_on_a_truncated_file_and_0_on_an_intact_one(tmp_path, capsys):
    good = tmp_path / "good.mcap"
    write_session(good, n=200)
    cut = tmp_path / "cut.mcap"
    data = good.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert main(["info", "--verify", str(good)]) == 0
    assert "every chunk's CRC checks" in capsys.readouterr().out
    assert main(["info", "--verify", str(cut)]) == 1
    out = capsys.readouterr().out
    assert "INCOMPLETE" in out and "verify: INCOMPLETE" in out
    assert main(["info", "--verify", "--json", str(cut)]) == 1
    assert json.loads(capsys.readouterr().out)["complete"] is False
    # without --verify, info describes what it can and succeeds (the file is readable)
    assert main(["info", str(cut)]) == 0
    capsys.readouterr()
    assert main(["info", "--verify", str(tmp_path / "missing.mcap")]) == 1
    assert "cannot open" in capsys.readouterr().err


KEY = "episervo/m/camera/image"


class GatedWriter:
    """The recorder's file behind a gate (a writer held up by a slow disk), failing the write
    of one image (a disk error)."""

    def __init__(self, rec, gate, fail_seq: int):
        self.rec, self.gate, self.fail_seq = rec, gate, fail_seq

    def write(self, key, data, t_ns):
        assert self.gate.wait(60.0)
        if ImageMsg.decode(data).seq == self.fail_seq:
            raise OSError("no space left on device")
        return self.rec.write(key, data, t_ns)

    def close(self, metadata=None):
        self.rec.close(metadata)


def camera_node(ep: str, run_dir=None):
    """A camera stand-in: a node named camera (its status and counters file count
    published_Image) that numbers its images 1, 2, ..."""
    from episervo.runtime import Node, ZenohOptions

    return Node("camera", ZenohOptions(connect=(ep,), robot="m", run_dir=run_dir))


def publish(cam, pub, seqs, lost=()):
    """Images ``seqs``; a seq in ``lost`` is counted as published and never sent (lost on
    the way). Returns how many were sent."""
    img = np.zeros((32, 32), np.uint8)
    sent = 0
    for seq in seqs:
        if seq in lost:
            cam.counters.inc("published_Image")
            continue
        pub.put(ImageMsg.from_array(img, seq * 0.1, seq))
        sent += 1
    return sent


@pytest.mark.multiprocess
def test_every_published_image_is_recorded_or_counted_as_missed(tmp_path):
    """40 images numbered 1-40: 1-3 lost before the first received, 10, 11 and 20 in
    between, 39 and 40 after the last; the writer is held up while they come, so its queue
    (20 images) fills and 12 are dropped; one write fails. published = recorded + missed,
    exactly, each cause counted, in the file, in the status and in its counters file."""
    from episervo.recording import recording_info
    from episervo.runtime import ZenohOptions
    from episervo_services.recorder import RecorderNode

    run = tmp_path / "run"
    run.mkdir()
    size = len(ImageMsg.from_array(np.zeros((32, 32), np.uint8), 0.1, 1).encode())
    lost = {1, 2, 3, 10, 11, 20, 39, 40}
    ep = free_endpoint()
    with router(ep):
        rec = RecorderNode(
            ZenohOptions(connect=(ep,), robot="m", run_dir=str(run)),
            threading.Event(),
            output=str(run / "s.mcap"),
            max_queue_bytes=20 * size,
        )
        with rec:
            gate = threading.Event()
            rec.out.rec = GatedWriter(rec.out.rec, gate, fail_seq=5)
            with camera_node(ep, str(run)) as cam:  # started after the recorder, as launched
                pub = cam.publisher(KEY, block=True)
                assert cam.wait_matched([pub], 20.0)
                sent = publish(cam, pub, range(1, 41), lost)
                assert wait_for(lambda: rec.counters.get("received") >= sent, 60.0)
                live = rec.record()["missed_why"][KEY]
                gate.set()
            # the camera has stopped (its counters file says 40), then the recorder stops
    assert live["why"]["before_first_or_after_last"] is None  # not known before the end
    info = recording_info(run / "s.mcap")
    recorded = info["channels"][KEY]["count"]
    m = info["missed"][KEY]
    assert recorded == 19  # 20 queued, one failed to write
    assert m["why"] == {
        "seq_gaps": 3,
        "before_first_or_after_last": 5,
        "queue_full": 12,
        "write_error": 1,
        "after_close": 0,
    }
    assert m["published"] == 40 and recorded + m["missed"] == 40
    counted = json.loads((run / "recorder.counters.json").read_text())
    assert counted["missed"] == {KEY: m["missed"]} and counted["missed_why"][KEY] == m
    assert counted["counters"]["queue_full"] == 12
    assert main(["info", str(run / "s.mcap")]) == 0


@pytest.mark.multiprocess
def test_a_camera_running_before_the_recorder_is_counted_from_the_recorders_start(tmp_path, capsys):
    """What a running camera published before the recorder started is no loss: with none
    lost since, nothing is missed."""
    from episervo.recording import recording_info
    from episervo.runtime import ZenohOptions
    from episervo_services.recorder import RecorderNode

    ep = free_endpoint()
    with router(ep), camera_node(ep) as cam:
        pub = cam.publisher(KEY, block=True)
        publish(cam, pub, range(1, 6))  # nobody listens yet
        assert cam.flush(10.0)  # they have passed the router before the recorder subscribes
        rec = RecorderNode(
            ZenohOptions(connect=(ep,), robot="m"),
            threading.Event(),
            output=str(tmp_path / "s.mcap"),
        )
        with rec:
            assert cam.wait_matched([pub], 20.0)
            sent = publish(cam, pub, range(6, 16))
            assert wait_for(lambda: rec.counters.get("received") >= sent, 60.0)
    info = recording_info(tmp_path / "s.mcap")
    m = info["missed"][KEY]
    assert info["channels"][KEY]["count"] == 10
    assert m["published"] == 10 and m["missed"] == 0
    assert main(["info", str(tmp_path / "s.mcap")]) == 0
    assert "missed: camera/image 0 of 10 published" in capsys.readouterr().out


def test_the_queue_counts_what_comes_after_it_finished(tmp_path):
    from episervo.recording import McapRecorder, read_recording
    from episervo.recording.queue_writer import WriteQueue

    warned = []
    q = WriteQueue(
        McapRecorder(tmp_path / "q.mcap"), threading.Lock(), lambda c, *_: warned.append(c)
    )
    q.start()
    img = ImageMsg.from_array(np.zeros((8, 8), np.uint8), 0.0, 1).encode()
    assert q.put(KEY, img, 1)
    q.finish()
    assert not q.put(KEY, ImageMsg.from_array(np.zeros((8, 8), np.uint8), 0.0, 2).encode(), 2)
    assert q.missed.summary()[KEY]["why"]["after_close"] == 1 and warned == ["after_close"]
    assert len(read_recording(tmp_path / "q.mcap").messages) == 1
