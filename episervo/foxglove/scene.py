"""What a person looking at a robot wants to see, as Foxglove messages.

:class:`SceneBuilder` turns decoded episervo messages into Foxglove's own message types (the
SDK's, encoded as protobuf with the schemas it ships) and plain JSON objects for plots. The
live view (``episervo view``) and ``episervo export foxglove`` both use it, so a recording
exported afterwards shows the same channels as the live view did.

Topics, all under ``/<robot>`` (one viewer or export can hold several robots):

==========================  =========================  ======================================
topic                       schema                     what
==========================  =========================  ======================================
``camera/image``            foxglove.CompressedImage   the current image (JPEG or PNG)
``camera/annotations``      foxglove.ImageAnnotations  desired (red) and current (green)
                                                       features, a line between each pair,
                                                       the bi-conics (blue), the epipoles once
                                                       aligned (yellow)
``tf``                      foxglove.FrameTransforms   world -> <robot>/base_link (odometry),
                                                       base_link -> <robot>/camera
``scene``                   foxglove.SceneUpdate       the robot, its path, the true path
                                                       (simulation)
``controller``              JSON (episervo.view.*)     phase, xi, log10 xi, s, pairs, command,
                                                       heading and distance estimates
``tracker``                 JSON                       status, reason, pairs, compute time
``command``                 JSON                       the velocity command sent to the base
``odometry``                JSON                       pose, velocity, e-stop, timed out
==========================  =========================  ======================================

Pixel coordinates: episervo puts pixel centres on integers (OpenCV); Foxglove puts the
top-left corner of the top-left pixel at (0, 0), so annotations are shifted by half a pixel.
"""

from __future__ import annotations

import math
import typing
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np
from foxglove import messages as fg

from ..biconic import auto_epipolar, biconic_polyline, epipole_pixels
from ..messages import (
    CalibrationMsg,
    CompressedImageMsg,
    CompressedVideoMsg,
    ControllerStateMsg,
    ImageMsg,
    MatchesMsg,
    OdometryMsg,
    PoseMsg,
    TwistMsg,
)

PHASES: tuple[str, ...] = typing.get_args(typing.get_type_hints(ControllerStateMsg)["phase"])
TRACKER_STATES: tuple[str, ...] = typing.get_args(typing.get_type_hints(MatchesMsg)["status"])
#: phases in which the views differ by a translation, so the epipoles mean something
ALIGNED_PHASES = ("TRANSLATE", "DONE")

RED = fg.Color(r=0.95, g=0.2, b=0.2, a=1.0)
GREEN = fg.Color(r=0.2, g=0.9, b=0.3, a=1.0)
BLUE = fg.Color(r=0.3, g=0.6, b=1.0, a=0.55)
GREY = fg.Color(r=0.8, g=0.8, b=0.8, a=0.6)
YELLOW = fg.Color(r=1.0, g=0.85, b=0.1, a=1.0)
PATH = fg.Color(r=0.2, g=0.7, b=1.0, a=1.0)
TRUTH = fg.Color(r=1.0, g=0.6, b=0.1, a=0.8)


def _n(x) -> float | None:
    """A JSON number (None for NaN and infinities, which JSON cannot hold)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _num(desc: str, unit: str = "") -> dict:
    return {"type": ["number", "null"], "description": desc + (f" [{unit}]" if unit else "")}


#: JSON Schemas of the plot channels (the export and the live view declare these)
PLOT_SCHEMAS: dict[str, dict] = {
    "controller": {
        "title": "episervo.view.Controller",
        "type": "object",
        "properties": {
            "phase": {"type": "string", "enum": list(PHASES)},
            "phase_index": {"type": "integer", "description": "index in " + ", ".join(PHASES)},
            "reason": {"type": "string"},
            "xi": _num("auto-epipolar measure sigma_3^2/sigma_2"),
            "log10_xi": _num("log10 of xi (plots better)"),
            "s": _num("summed bi-conic arc lengths", "px"),
            "n_pairs": {"type": "integer"},
            "vx": _num("commanded forward speed", "m/s"),
            "vy": _num("commanded left speed", "m/s"),
            "omega": _num("commanded turn rate", "rad/s"),
            "heading_estimate_deg": _num("estimated heading error", "deg"),
            "distance_estimate": _num("estimated distance to the goal", "m"),
            "compute_ms": _num("controller step time", "ms"),
        },
        "required": ["phase", "phase_index", "reason", "n_pairs"],
    },
    "tracker": {
        "title": "episervo.view.Tracker",
        "type": "object",
        "properties": {
            "status": {"type": "string", "enum": list(TRACKER_STATES)},
            "status_index": {"type": "integer", "description": "0 OK, 1 DEGRADED, 2 LOST"},
            "reason": {"type": "string"},
            "n_pairs": {"type": "integer"},
            "median_displacement_px": _num("median distance desired -> current", "px"),
            "compute_ms": _num("tracker step time", "ms"),
        },
        "required": ["status", "status_index", "reason", "n_pairs"],
    },
    "command": {
        "title": "episervo.view.Command",
        "type": "object",
        "properties": {
            "vx": _num("forward", "m/s"),
            "vy": _num("left", "m/s"),
            "omega": _num("counter-clockwise", "rad/s"),
            "speed": _num("linear speed", "m/s"),
        },
        "required": ["vx", "vy", "omega", "speed"],
    },
    "odometry": {
        "title": "episervo.view.Odometry",
        "type": "object",
        "properties": {
            "x": _num("", "m"),
            "y": _num("", "m"),
            "theta_deg": _num("heading", "deg"),
            "vx": _num("", "m/s"),
            "vy": _num("", "m/s"),
            "omega": _num("", "rad/s"),
            "estop": {"type": "boolean"},
            "timed_out": {"type": "boolean"},
        },
        "required": ["x", "y", "theta_deg", "estop", "timed_out"],
    },
}


def _stamp(t: float) -> fg.Timestamp:
    sec = int(math.floor(t))
    return fg.Timestamp(sec, min(int((t - sec) * 1e9), 999_999_999))


def _quat_z(theta: float) -> fg.Quaternion:
    return fg.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def _points(px: np.ndarray) -> list:
    """(N, 2) episervo pixels -> Foxglove points (half a pixel shifted, see the module doc)."""
    return [fg.Point2(x=float(u) + 0.5, y=float(v) + 0.5) for u, v in px]


def _stroke(ts, kind, px: np.ndarray, color, thickness: float, fill: bool = False):
    """A points annotation of (N, 2) episervo pixels: points, lines or a line strip."""
    return fg.PointsAnnotation(
        timestamp=ts,
        type=kind,
        points=_points(px),
        outline_color=color,
        fill_color=color if fill else None,
        thickness=thickness,
    )


def _finite_runs(poly: np.ndarray) -> list[np.ndarray]:
    """The pieces of a (K, 2) polyline between its NaN rows, each at least 2 points."""
    ok = np.isfinite(poly).all(axis=1)
    runs, start = [], None
    for i, good in enumerate(np.append(ok, False)):
        if good and start is None:
            start = i
        elif not good and start is not None:
            if i - start >= 2:
                runs.append(poly[start:i])
            start = None
    return runs


#: the message type of each key suffix :meth:`SceneBuilder.feed` takes
FEEDS: dict[str, type] = {
    "camera/calibration": CalibrationMsg,
    "tracker/matches": MatchesMsg,
    "controller/state": ControllerStateMsg,
    "base/cmd_vel": TwistMsg,
    "base/odom": OdometryMsg,
    "sim/pose": PoseMsg,
}

#: the scene (robot and path) is sent at most this often, s
SCENE_PERIOD_S = 1.0


def plot_schema(topic: str) -> dict:
    """The JSON Schema of a plot topic (``/<robot>/controller``, ...)."""
    return PLOT_SCHEMAS[topic.rsplit("/", 1)[-1]]


@dataclass
class ViewOptions:
    """image_format: jpeg or png for images that arrive raw. jpeg_quality: 1-100.
    max_conics: bi-conics drawn (evenly chosen by track id; each costs 121 projections).
    path_points: poses kept for the path (older ones thinned out)."""

    image_format: str = "jpeg"
    jpeg_quality: int = 80
    max_conics: int = 24
    path_points: int = 4000

    def __post_init__(self):
        if self.image_format not in ("jpeg", "png"):
            raise ValueError(f"image_format must be jpeg or png, got {self.image_format!r}")
        if not 1 <= int(self.jpeg_quality) <= 100:
            raise ValueError(f"jpeg_quality must be 1-100, got {self.jpeg_quality}")
        if int(self.max_conics) < 0:
            raise ValueError(f"the number of bi-conics must be >= 0, got {self.max_conics}")
        if int(self.path_points) < 2:
            raise ValueError(f"path_points must be >= 2, got {self.path_points}")


class _Path:
    """Poses for a path line, thinned to at most ``cap`` points (every other one dropped when
    full) so that memory and message size stay bounded over a long run."""

    def __init__(self, cap: int):
        self.cap, self.pts, self.every, self._n = cap, deque(), 1, 0

    def add(self, x: float, y: float) -> None:
        self._n += 1
        if self._n % self.every:
            return
        self.pts.append((x, y))
        if len(self.pts) >= self.cap:
            self.pts = deque(list(self.pts)[::2])
            self.every *= 2


class SceneBuilder:
    """Decoded episervo messages of one robot in, ``(topic, message)`` pairs out: a Foxglove
    message object (``foxglove.messages``) or a JSON dict for a :data:`PLOT_SCHEMAS` channel.

    Feed the calibration first (images are annotated only once it is known). Not thread-safe:
    a caller with several threads holds one lock around it."""

    def __init__(self, robot: str, options: ViewOptions | None = None):
        self.robot, self.opt = robot, options or ViewOptions()
        self.camera = None
        self.mount_height = 0.0
        self.matches: MatchesMsg | None = None
        self.phase = "ALIGN"
        self.path, self.truth = _Path(self.opt.path_points), _Path(self.opt.path_points)
        self.odom: OdometryMsg | None = None
        self._handlers = {
            "camera/calibration": self.calibration,
            "tracker/matches": self.matches_msg,
            "controller/state": self.state,
            "base/cmd_vel": self.command,
            "base/odom": self.odometry,
            "sim/pose": self.true_pose,
        }

    def topic(self, name: str) -> str:
        return f"/{self.robot}/{name}"

    def feed(self, suffix: str, msg) -> list:
        """Any message of the robot by its key's suffix (``base/odom``, ...): what it shows,
        images and annotations excepted (:meth:`image`, :meth:`annotations`: the caller
        decides when they are worth their cost)."""
        handler = self._handlers.get(suffix)
        if handler is None or not isinstance(msg, FEEDS[suffix]):
            return []
        return handler(msg)

    @property
    def base_frame(self) -> str:
        return f"{self.robot}/base_link"

    # ---------------------------------------------------------------- inputs
    def calibration(self, msg: CalibrationMsg) -> list:
        self.camera = msg.to_camera()
        self.mount_height = msg.mount_height or 0.0
        return []

    def matches_msg(self, msg: MatchesMsg) -> list:
        self.matches = msg
        d = np.linalg.norm(msg.current_px - msg.desired_px, axis=1) if len(msg.ids) else []
        return [
            (
                self.topic("tracker"),
                {
                    "status": msg.status,
                    "status_index": TRACKER_STATES.index(msg.status),
                    "reason": msg.reason,
                    "n_pairs": len(msg.ids),
                    "median_displacement_px": _n(np.median(d)) if len(d) else None,
                    "compute_ms": _n(msg.compute_ms),
                },
            )
        ]

    def state(self, msg: ControllerStateMsg) -> list:
        self.phase = msg.phase
        he = msg.heading_estimate
        return [
            (
                self.topic("controller"),
                {
                    "phase": msg.phase,
                    "phase_index": PHASES.index(msg.phase),
                    "reason": msg.reason,
                    "xi": _n(msg.xi),
                    "log10_xi": _n(math.log10(msg.xi)) if msg.xi > 0 else None,
                    "s": _n(msg.s),
                    "n_pairs": msg.n_pairs,
                    "vx": _n(msg.vx),
                    "vy": _n(msg.vy),
                    "omega": _n(msg.omega),
                    "heading_estimate_deg": _n(math.degrees(he)) if he is not None else None,
                    "distance_estimate": _n(msg.distance_estimate),
                    "compute_ms": _n(msg.compute_ms),
                },
            )
        ]

    def command(self, msg: TwistMsg) -> list:
        return [
            (
                self.topic("command"),
                {
                    "vx": _n(msg.vx),
                    "vy": _n(msg.vy),
                    "omega": _n(msg.omega),
                    "speed": _n(math.hypot(msg.vx, msg.vy)),
                },
            )
        ]

    def odometry(self, msg: OdometryMsg) -> list:
        self.odom = msg
        self.path.add(msg.x, msg.y)
        tf = fg.FrameTransforms(
            transforms=[
                fg.FrameTransform(
                    timestamp=_stamp(msg.stamp),
                    parent_frame_id="world",
                    child_frame_id=self.base_frame,
                    translation=fg.Vector3(x=msg.x, y=msg.y, z=0.0),
                    rotation=_quat_z(msg.theta),
                ),
                fg.FrameTransform(
                    timestamp=_stamp(msg.stamp),
                    parent_frame_id=self.base_frame,
                    child_frame_id=f"{self.robot}/camera",
                    translation=fg.Vector3(x=0.0, y=0.0, z=self.mount_height),
                    rotation=_quat_z(0.0),
                ),
            ]
        )
        js = {
            "x": _n(msg.x),
            "y": _n(msg.y),
            "theta_deg": _n(math.degrees(msg.theta)),
            "vx": _n(msg.vx),
            "vy": _n(msg.vy),
            "omega": _n(msg.omega),
            "estop": msg.estop,
            "timed_out": msg.timed_out,
        }
        return [(self.topic("tf"), tf), (self.topic("odometry"), js)]

    def true_pose(self, msg: PoseMsg) -> list:
        self.truth.add(msg.x, msg.y)
        return []

    # ---------------------------------------------------------------- outputs
    def scene(self, stamp: float) -> list:
        """The robot (a box and an arrow in its own frame) and its paths (world frame)."""
        ts = _stamp(stamp)
        ents = [
            fg.SceneEntity(
                timestamp=ts,
                frame_id=self.base_frame,
                id=f"{self.robot}/robot",
                frame_locked=True,
                cubes=[
                    fg.CubePrimitive(
                        pose=fg.Pose(position=fg.Vector3(x=0, y=0, z=0.1), orientation=_quat_z(0)),
                        size=fg.Vector3(x=0.4, y=0.4, z=0.2),
                        color=GREY,
                    )
                ],
                arrows=[
                    fg.ArrowPrimitive(
                        pose=fg.Pose(position=fg.Vector3(x=0, y=0, z=0.25), orientation=_quat_z(0)),
                        shaft_length=0.3,
                        shaft_diameter=0.03,
                        head_length=0.1,
                        head_diameter=0.08,
                        color=PATH,
                    )
                ],
            )
        ]
        for name, path, color in (("path", self.path, PATH), ("true_path", self.truth, TRUTH)):
            if len(path.pts) >= 2:
                ents.append(
                    fg.SceneEntity(
                        timestamp=ts,
                        frame_id="world",
                        id=f"{self.robot}/{name}",
                        lines=[
                            fg.LinePrimitive(
                                type=fg.LinePrimitiveLineType.LineStrip,
                                thickness=0.02,
                                color=color,
                                points=[fg.Point3(x=x, y=y, z=0.01) for x, y in path.pts],
                            )
                        ],
                    )
                )
        return [(self.topic("scene"), fg.SceneUpdate(entities=ents))]

    def image(
        self, msg: ImageMsg | CompressedImageMsg | CompressedVideoMsg, name: str = "camera/image"
    ) -> list:
        """The image, compressed (a compressed one passes through as it is; a video frame
        becomes a ``foxglove.CompressedVideo``, which Foxglove plays)."""
        if isinstance(msg, CompressedVideoMsg):
            return [
                (
                    self.topic(name),
                    fg.CompressedVideo(
                        timestamp=_stamp(msg.stamp),
                        frame_id=f"{self.robot}/camera",
                        data=bytes(msg.data),
                        format=msg.format,
                    ),
                )
            ]
        if isinstance(msg, CompressedImageMsg):
            data, fmt = bytes(msg.data), msg.format
        else:
            arr = msg.to_array()
            if self.opt.image_format == "jpeg":
                q = [cv2.IMWRITE_JPEG_QUALITY, self.opt.jpeg_quality]
                ok, buf = cv2.imencode(".jpg", arr, q)
            else:
                ok, buf = cv2.imencode(".png", arr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
            if not ok:  # pragma: no cover - OpenCV encodes any mono8/bgr8 array
                return []
            data, fmt = buf.tobytes(), self.opt.image_format
        return [
            (
                self.topic(name),
                fg.CompressedImage(
                    timestamp=_stamp(msg.stamp),
                    frame_id=f"{self.robot}/camera",
                    data=data,
                    format=fmt,
                ),
            )
        ]

    def annotations(self, m: MatchesMsg) -> list:
        """The annotations of one tracker frame, stamped as its image (the tracker copies the
        image's stamp), so that Foxglove draws them on that image."""
        return [(self.topic("camera/annotations"), self._annotations(m))]

    def _annotations(self, m: MatchesMsg) -> fg.ImageAnnotations:
        ts = _stamp(m.stamp)
        pts = []
        if len(m.ids):
            pairs = np.stack([m.desired_px, m.current_px], 1).reshape(-1, 2)
            pts.append(_stroke(ts, fg.PointsAnnotationType.LineList, pairs, GREY, 1.0))
            for px, color in ((m.desired_px, RED), (m.current_px, GREEN)):
                pts.append(_stroke(ts, fg.PointsAnnotationType.Points, px, color, 4.0, fill=True))
        circles: list = []
        texts: list = []
        if self.camera is not None and len(m.ids) >= 2:
            ud = self.camera.back_project(m.desired_px)
            ua = self.camera.back_project(m.current_px)
            ok = np.isfinite(ud).all(axis=1) & np.isfinite(ua).all(axis=1)  # outside the rim
            ud, ua, ids = ud[ok], ua[ok], m.ids[ok]
            order = np.argsort(ids)
            n = min(self.opt.max_conics, len(order))
            pick = order[np.linspace(0, len(order) - 1, n).astype(int)]
            for i in pick:
                if np.linalg.norm(np.cross(ud[i], ua[i])) < 1e-9:
                    continue  # the pair already matches: no plane, no conic
                for run in _finite_runs(biconic_polyline(self.camera, ud[i], ua[i], 121)):
                    pts.append(_stroke(ts, fg.PointsAnnotationType.LineStrip, run, BLUE, 1.0))
            if self.phase in ALIGNED_PHASES and len(ids) >= 3:
                ae = auto_epipolar(ud, ua)
                for k, (u, v) in enumerate(epipole_pixels(self.camera, ae.l)):
                    if not (np.isfinite(u) and np.isfinite(v)):
                        continue
                    cu, cv = float(u) + 0.5, float(v) + 0.5
                    circles.append(
                        fg.CircleAnnotation(
                            timestamp=ts,
                            position=fg.Point2(x=cu, y=cv),
                            diameter=18.0,
                            thickness=3.0,
                            outline_color=YELLOW,
                        )
                    )
                    texts.append(
                        fg.TextAnnotation(
                            timestamp=ts,
                            position=fg.Point2(x=cu + 12, y=cv - 12),
                            text="e+" if k == 0 else "e-",
                            font_size=14.0,
                            text_color=YELLOW,
                        )
                    )
        return fg.ImageAnnotations(points=pts, circles=circles, texts=texts)
