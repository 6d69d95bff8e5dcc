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
    RouteStateMsg,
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
            stamp=3.0,
            seq=4,
            status="DEGRADED",
            reason="3 verified pairs (< 60)",
            ids=ids,
            desired_px=d,
            current_px=d + 0.5,
            quality=np.array([1.0, 0.5, 0.25], np.float32),
            compute_ms=12.5,
        ),
        TwistMsg(1.5, 7, 0.1, -0.2, 0.3),
        OdometryMsg(
            stamp=2.0,
            seq=8,
            x=1.0,
            y=-2.0,
            theta=0.5,
            vx=0.1,
            vy=0.0,
            omega=-0.05,
            estop=False,
            timed_out=True,
        ),
        PoseMsg(2.0, 8, 10.0, 7.0, math.pi / 4),
        EstopMsg(3.5, True, "operator"),
        EstopMsg(3.75, False, None),
        ControllerStateMsg(
            stamp=1.0,
            seq=2,
            phase="ROTATE",
            reason="rotating",
            xi=0.0123,
            s=math.nan,
            n_pairs=12,
            vx=0.0,
            vy=0.0,
            omega=0.1,
        ),
        ControllerStateMsg(
            stamp=9.0,
            seq=300,
            phase="DONE",
            reason="arrived",
            xi=1e-6,
            s=0.8,
            n_pairs=88,
            vx=0.0,
            vy=0.0,
            omega=0.0,
            heading_estimate=0.01,
            compute_ms=3.2,
            distance_estimate=0.004,
            noise_px=0.3,
        ),
        TeachMsg(5.0),
        CalibrationMsg.from_camera(
            UnifiedCamera(
                xi=0.9,
                fx=300.0,
                fy=301.0,
                cx=320.5,
                cy=318.0,
                skew=0.25,
                k1=-0.2,
                k2=0.03,
                p1=0.001,
                p2=-0.0005,
                rim_px=300.0,
                inner_px=40.0,
            ),
            1.0,
            0.8,
        ),
        # the compressed bytes as given: the wire format, not an encoder's output, is golden
        CompressedImageMsg(
            stamp=4.5,
            seq=9,
            width=24,
            height=16,
            encoding="mono8",
            format="png",
            data=b"\x89PNG\r\n\x1a\n" + bytes(range(24)),
        ),
        CompressedVideoMsg(
            stamp=4.6,
            seq=10,
            width=24,
            height=16,
            encoding="mono8",
            format="h264",
            keyframe=True,
            frame=0,
            data=b"\x00\x00\x00\x01\x67" + bytes(8),
        ),
        ParamsMsg(
            stamp=1700000001.5,
            node="controller",
            values='{"alpha": 3.0, "limits.v_max": 0.8}',
            live='["alpha"]',
        ),
        ParamsMsg(
            stamp=1700000002.0,
            node="tracker",
            values='{"max_pairs": 250}',
            live="[]",
            ok=False,
            reason="tracker.max_pairs is read at start",
            last_frame=17,
        ),
        RouteStateMsg(
            stamp=1700000003.0,
            route="tour",
            key=3,
            keys_total=9,
            phase="EN_ROUTE",
            desired_stamp=1700000002.75,
            switches=3,
            reason="in reach: 2.9 cm estimated (< 3.0 cm)",
            switched=True,
            recoveries_left=3,
        ),
        RouteStateMsg(
            stamp=1700000004.0,
            route="tour",
            key=7,
            keys_total=9,
            phase="LOST",
            desired_stamp=1700000003.5,
            switches=7,
            reason="in reach: 33.0 cm estimated (< 35.0 cm)",
            lost="LOST at key 7: FAILED: 3 usable pairs (< 8) on 15 frames",
            recoveries=3,
        ),
    ]


def golden_name(i: int, msg) -> str:
    return f"{i:02d}-{msg.NAME}.msgpack"


if __name__ == "__main__":
    GOLDEN.mkdir(exist_ok=True)
    for i, m in enumerate(wire_samples()):
        (GOLDEN / golden_name(i, m)).write_bytes(m.encode())
    print(f"wrote {len(wire_samples())} files to {GOLDEN}")
