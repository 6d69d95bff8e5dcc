"""The recorder's account of missed images when a publisher restarts with its seq going on
(a lockstep base restores its seq from its state file, and its camera numbers frames by
pose seq): its lives are told apart by pid, published is summed over them, or stated as
not known, never a wrong exact number; and images published while the recorder starts
are counted once (episervo.recording.loss, episervo_services.recorder)."""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from conftest import free_endpoint, router, wait_for
from episervo.cli.main import main
from episervo.messages import ImageMsg
from episervo.runtime import Node, ZenohOptions
from test_recording_integrity import KEY, camera_node, publish

pytestmark = pytest.mark.multiprocess

ROOT = Path(__file__).resolve().parents[1]


class Camera(Node):
    """A camera stand-in (see test_recording_integrity.camera_node) whose status and
    counters file may name another pid (another process's life, in this one), and that may
    publish while it answers its first status (a camera at 30 Hz while a recorder starts)."""

    def __init__(self, ep: str, run_dir=None, pid: int | None = None):
        super().__init__("camera", ZenohOptions(connect=(ep,), robot="m", run_dir=run_dir))
        self.pid, self.on_first_record = pid, None

    def record(self) -> dict:
        if self.on_first_record is not None:
            hook, self.on_first_record = self.on_first_record, None
            hook()
        rec = super().record()
        if self.pid is not None:
            rec["pid"] = self.pid
        return rec


def recorder(ep: str, run, name="s.mcap"):
    from episervo_services.recorder import RecorderNode

    opt = ZenohOptions(connect=(ep,), robot="m", run_dir=str(run))
    return RecorderNode(opt, threading.Event(), output=str(run / name))


def newest(rec) -> int | None:
    with rec.counters.lock:
        return rec.out.missed.seq.top.get(KEY)


def knows(rec, pid: int) -> bool:
    with rec.counters.lock:
        return pid in rec.out.missed.lives.get(KEY, {})


def test_images_published_while_the_recorder_starts_are_counted_once(tmp_path):
    """Images 6-8 go out as the recorder asks the camera's count at its start: before it
    subscribes, so they are before its count, not received and not published since."""
    from episervo.recording import recording_info

    run = tmp_path / "run"
    run.mkdir()
    ep = free_endpoint()
    with router(ep), Camera(ep) as cam:
        pub = cam.publisher(KEY, block=True)
        publish(cam, pub, range(1, 6))
        assert cam.flush(10.0)
        cam.on_first_record = lambda: publish(cam, pub, range(6, 9))
        with recorder(ep, run) as rec:
            assert cam.wait_matched([pub], 20.0)
            publish(cam, pub, range(9, 19))
            assert wait_for(lambda: newest(rec) == 18, 60.0)
    info = recording_info(run / "s.mcap")
    m, recorded = info["missed"][KEY], info["channels"][KEY]["count"]
    assert recorded + m["missed"] == m["published"], (recorded, m)
    assert (recorded, m["published"], m["missed"]) == (10, 10, 0), m


def test_a_clean_restart_with_seq_going_on_sums_both_lives(tmp_path):
    """Life 1 (images 1-10: 1 lost before the first, 5 in a gap) exits and writes its
    counters; life 2, another pid, goes on at 11 (20 lost after the last): published is
    both lives' 20, recorded + missed = 20, each cause counted."""
    from episervo.recording import recording_info

    run = tmp_path / "run"
    run.mkdir()
    ep = free_endpoint()
    other = os.getpid() + 1_000_000  # not a pid of this machine: another process's life
    with router(ep), recorder(ep, run) as rec:
        with Camera(ep, str(run), pid=other) as cam:
            pub = cam.publisher(KEY, block=True)
            assert cam.wait_matched([pub], 20.0)
            publish(cam, pub, range(1, 11), lost={1, 5})
            assert wait_for(lambda: newest(rec) == 10, 60.0)
        with camera_node(ep, str(run)) as cam:
            pub = cam.publisher(KEY, block=True)
            assert cam.wait_matched([pub], 20.0)
            # told apart once the recorder knows this life (it then has read life 1's count)
            assert wait_for(lambda: knows(rec, os.getpid()), 60.0)
            publish(cam, pub, range(11, 21), lost={20})
            assert wait_for(lambda: newest(rec) == 19, 60.0)
    info = recording_info(run / "s.mcap")
    m, recorded = info["missed"][KEY], info["channels"][KEY]["count"]
    assert m["published"] == 20 and recorded == 17 and recorded + m["missed"] == 20, m
    assert m["lives"] == [other, os.getpid()] and m["unknown_why"] is None, m
    assert m["why"]["seq_gaps"] == 1 and m["why"]["before_first_or_after_last"] == 2, m


LIFE = """
import sys
import numpy as np
from episervo.messages import ImageMsg
from episervo.runtime import Node, ZenohOptions
with Node("camera", ZenohOptions(connect=(sys.argv[1],), robot="m")) as cam:
    pub = cam.publisher(sys.argv[2], block=True)
    assert cam.wait_matched([pub], 60.0)
    img = np.zeros((32, 32), np.uint8)
    for seq in range(1, 11):
        if seq == 4:  # lost on the way
            cam.counters.inc("published_Image")
        else:
            pub.put(ImageMsg.from_array(img, seq * 0.1, seq))
    assert cam.flush(10.0)
    print("sent", flush=True)
    sys.stdin.read()  # until killed
"""


def test_a_sigkilled_publisher_restarted_with_seq_going_on_is_not_counted_wrong(tmp_path, capsys):
    """Life 1, a process, publishes 1-10 (4 lost) and is SIGKILLed: it leaves no count.
    Life 2 goes on at 11 and writes its counters (10). Its seq shows no restart, yet the
    published count is not life 2's 10: it is stated as not known, naming the killed pid,
    and the missed count is the gaps', a lower bound said as one."""
    from episervo.recording import recording_info

    run = tmp_path / "run"
    run.mkdir()
    ep = free_endpoint()
    with router(ep), recorder(ep, run) as rec:
        proc = subprocess.Popen(
            [sys.executable, "-c", LIFE, ep, KEY],
            cwd=ROOT,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert proc.stdout is not None and proc.stdout.readline() == "sent\n"
            assert wait_for(lambda: newest(rec) == 10 and knows(rec, proc.pid), 60.0)
            proc.kill()
            proc.wait(30)
        finally:
            if proc.poll() is None:
                proc.kill()
        with camera_node(ep, str(run)) as cam:
            pub = cam.publisher(KEY, block=True)
            assert cam.wait_matched([pub], 20.0)
            publish(cam, pub, range(11, 21))
            assert wait_for(lambda: newest(rec) == 20, 60.0)
    info = recording_info(run / "s.mcap")
    m = info["missed"][KEY]
    assert info["channels"][KEY]["count"] == 19 and m["restarts"] == 0  # seq went on
    assert m["published"] is None and m["why"]["before_first_or_after_last"] is None, m
    assert m["missed"] == 1 and m["why"]["seq_gaps"] == 1, m
    assert f"pid {proc.pid} left no count" in m["unknown_why"], m
    assert m["lives"][0] == proc.pid and os.getpid() in m["lives"], m
    counted = json.loads((run / "recorder.counters.json").read_text())
    assert counted["missed_why"][KEY] == m
    assert main(["info", str(run / "s.mcap")]) == 0
    out = capsys.readouterr().out
    assert "missed: camera/image at least 1 (1 seq gaps) (published not known: " in out, out


def test_gaps_holding_numbers_never_published_are_said_not_clamped():
    """A lockstep camera numbers frames by pose seq: a pose its base never got to it is a
    number no image had. With the count exact, missed is still exact (published -
    recorded), and the causes outside the gaps are said to be unknown, not 0."""
    from episervo.recording.loss import Missed, missed_line

    m = Missed()
    m.began(KEY, 7, 2)  # running at the start, 2 published before
    img = np.zeros((4, 4), np.uint8)
    for seq in (3, 4, 6, 7):  # 5 never rendered
        m.received(KEY, ImageMsg.from_array(img, 0.0, seq).encode())
    live = m.summary()[KEY]
    assert live["published"] is None and "taken at the recorder's end" in live["unknown_why"]
    m.ended(KEY, 7, 6)
    m.end_counted()
    s = m.summary()[KEY]
    assert s["published"] == 4 and s["missed"] == 0 and s["why"]["seq_gaps"] == 1
    assert s["why"]["before_first_or_after_last"] is None and "never published" in s["unknown_why"]
    assert "causes not known" in missed_line({KEY: s})
