"""One deterministic instance of every wire message, for the golden wire-bytes files
(tests/golden/<Name>.msgpack). Regenerate only on a deliberate protocol change:
``python tests/wire_samples.py`` (and bump the message's version)."""

import math
from pathlib import Path

import numpy as np

from episervo.camera import UnifiedCamera, default_camera
from episervo.messages import (
    CalibrationMsg,
    CompressedImageMsg,
    CompressedVideoMsg,
    ControllerStateMsg,
    EstopMsg,
    ImageMsg,
    MatchesMsg,
    OdometryMsg,
    ParamsMsg,
    PoseMsg,
    TeachMsg,
    TwistMsg,
)

GOLDEN = Path(__file__).resolve().parent / "golden"


def wire_samples() -> list:
    img = (np.arange(24 * 16) % 251).astype(np.uint8).reshape(16, 24)
    bgr = (np.arange(4 * 6 * 3) % 253).astype(np.uint8).reshape(4, 6, 3)
    ids = np.array([3, 1, 7], np.int64)
    d = np.array([[10.5, 20.25], [30.0, 40.125], [600.0, 1.0]])
    return [
        ImageMsg.from_array(img, 1700000000.25, 42),
        ImageMsg.from_array(bgr, 2.5, -1),
        CalibrationMsg.from_camera(default_camera(), 0.0, 1.0),
        MatchesMsg(
            3.0,
            4,
            "DEGRADED",
            "3 verified pairs (< 60)",
            ids,
            d,
            d + 0.5,
            np.array([1.0, 0.5, 0.25], np.float32),
            compute_ms=12.5,
        ),
        TwistMsg(1.5, 7, 0.1, -0.2, 0.3),
        OdometryMsg(2.0, 8, 1.0, -2.0, 0.5, 0.1, 0.0, -0.05, False, True),
        PoseMsg(2.0, 8, 10.0, 7.0, math.pi / 4),
        EstopMsg(3.5, True, "operator"),
        EstopMsg(3.75, False, None),
        ControllerStateMsg(1.0, 2, "ROTATE", "rotating", 0.0123, math.nan, 12, 0.0, 0.0, 0.1),
        ControllerStateMsg(
            9.0, 300, "DONE", "arrived", 1e-6, 0.8, 88, 0.0, 0.0, 0.0, 0.01, 3.2, 0.004, 0.3
        ),
        TeachMsg(5.0),
        CalibrationMsg.from_camera(
            UnifiedCamera(
                0.9,
                300.0,
                301.0,
                320.5,
                318.0,
                0.25,
                -0.2,
                0.03,
                0.001,
                -0.0005,
                rim_px=300.0,
                inner_px=40.0,
            ),
            1.0,
            0.8,
        ),
        # the compressed bytes as given: the wire format, not an encoder's output, is golden
        CompressedImageMsg(4.5, 9, 24, 16, "mono8", "png", b"\x89PNG\r\n\x1a\n" + bytes(range(24))),
        CompressedVideoMsg(
            4.6, 10, 24, 16, "mono8", "h264", True, 0, b"\x00\x00\x00\x01\x67" + bytes(8)
        ),
        ParamsMsg(1700000001.5, "controller", '{"alpha": 3.0, "limits.v_max": 0.8}', '["alpha"]'),
        ParamsMsg(
            1700000002.0,
            "tracker",
            '{"max_pairs": 250}',
            "[]",
            ok=False,
            reason="tracker.max_pairs is read at start",
            last_frame=17,
        ),
    ]


def golden_name(i: int, msg) -> str:
    return f"{i:02d}-{msg.NAME}.msgpack"


if __name__ == "__main__":
    GOLDEN.mkdir(exist_ok=True)
    for i, m in enumerate(wire_samples()):
        (GOLDEN / golden_name(i, m)).write_bytes(m.encode())
    print(f"wrote {len(wire_samples())} files to {GOLDEN}")
