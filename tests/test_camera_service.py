"""The virtual camera service's image latency (--latency): a delay line with its own thread."""

import threading
import time

import numpy as np
import pytest

from conftest import wait_for
from episervo.messages import ImageMsg
from episervo.transport import Counters
from services.camera import DelayLine, build, parser


class FakeService:
    def __init__(self):
        self.counters = Counters()
        self.stop = threading.Event()
        self.sent: list[tuple[float, ImageMsg]] = []

    def put(self, pub, msg) -> None:
        self.sent.append((time.monotonic(), msg))


def test_delay_line_publishes_each_image_its_latency_after_capture_in_order():
    svc = FakeService()
    line = DelayLine(svc, None, 0.1)
    img = np.zeros((4, 4), np.uint8)
    t0 = time.monotonic()
    captured = []
    try:
        for k in range(5):
            t = time.monotonic()
            captured.append(t)
            line.put(t, ImageMsg.from_array(img, 100.0 + k, k))
        assert wait_for(lambda: len(svc.sent) == 5, 5.0)
    finally:
        svc.stop.set()
        line.thread.join(2)
    assert [m.seq for _, m in svc.sent] == [0, 1, 2, 3, 4]
    assert [m.stamp for _, m in svc.sent] == [100.0 + k for k in range(5)]   # capture stamps
    for (t_sent, _), t_cap in zip(svc.sent, captured):
        assert t_sent >= t_cap + 0.1
    assert svc.sent[0][0] - t0 >= 0.1


def test_delay_line_is_bounded_and_counts_what_it_drops():
    svc = FakeService()
    line = DelayLine(svc, None, 30.0, limit=4)          # nothing comes due during the test
    img = np.zeros((2, 2), np.uint8)
    try:
        for k in range(10):
            line.put(time.monotonic(), ImageMsg.from_array(img, float(k), k))
        with line.cond:
            queued = [m.seq for _, m in line.queue]
    finally:
        svc.stop.set()
        line.thread.join(2)
    assert queued == [6, 7, 8, 9]
    assert svc.counters.snapshot()["latency_queue_dropped"] == 6
    assert svc.sent == []


def test_latency_needs_the_realtime_clock():
    with pytest.raises(SystemExit, match="needs --clock realtime"):
        build(parser().parse_args(["--latency", "0.1"]))
    assert build(parser().parse_args(["--clock", "realtime", "--latency", "0.1"])).latency_s == 0.1
