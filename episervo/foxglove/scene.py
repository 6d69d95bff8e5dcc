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
                                                       (simulation); a route's keys (given
                                                       to the view), the current one marked
``controller``              JSON (episervo.view.*)     phase, xi, log10 xi, s, pairs, command,
                                                       heading and distance estimates
``tracker``                 JSON                       status, reason, pairs, compute time
``command``                 JSON                       the velocity command sent to the base
``odometry``                JSON                       pose, velocity, e-stop, timed out
``route``                   JSON                       the key a repeat servoes to, phase,
                                                       switches, a loss
==========================  =========================  ======================================

The plot channels' rows and schemas are in :mod:`.plots`, the image annotations (and their
half-pixel shift) in :mod:`.annotations`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
from foxglove import messages as fg

from ..control.types import Phase
from ..messages import (
    CalibrationMsg,
    CompressedImageMsg,
    CompressedVideoMsg,
    ControllerStateMsg,
    ImageMsg,
    MatchesMsg,
    OdometryMsg,
    PoseMsg,
    RouteStateMsg,
    TwistMsg,
)
from .annotations import image_annotations
from .plots import (
    PLOT_SCHEMAS,
    command_row,
    controller_row,
    odometry_row,
    plot_schema,
    route_row,
    tracker_row,
)
from .primitives import GREEN, GREY, PATH, TRUTH, YELLOW
from .primitives import quat_z as _quat_z
from .primitives import stamp as _stamp

__all__ = ["FEEDS", "PLOT_SCHEMAS", "SCENE_PERIOD_S", "SceneBuilder", "ViewOptions", "plot_schema"]

#: the message type of each key suffix :meth:`SceneBuilder.feed` takes
FEEDS: dict[str, type] = {
    "camera/calibration": CalibrationMsg,
    "tracker/matches": MatchesMsg,
    "controller/state": ControllerStateMsg,
    "base/cmd_vel": TwistMsg,
    "base/odom": OdometryMsg,
    "sim/pose": PoseMsg,
    "route/state": RouteStateMsg,
}

#: the scene (robot and path) is sent at most this often, s
SCENE_PERIOD_S = 1.0


@dataclass
class ViewOptions:
    """image_format: jpeg or png for images that arrive raw. jpeg_quality: 1-100.
    max_conics: bi-conics drawn (evenly chosen by track id; each costs 121 projections).
    path_points: poses kept for the path (older ones thinned out). route_keys: the key poses
    of the route being repeated ((x m, y m, theta rad) each, the teach run's odometry frame,
    drawn in the world frame: the same on a simulated robot, offset on a robot whose
    odometry started elsewhere), from its route.toml; empty: none drawn."""

    image_format: str = "jpeg"
    jpeg_quality: int = 80
    max_conics: int = 24
    path_points: int = 4000
    route_keys: tuple[tuple[float, float, float], ...] = ()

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
        self.phase = Phase.ALIGN.value
        self.path, self.truth = _Path(self.opt.path_points), _Path(self.opt.path_points)
        self.odom: OdometryMsg | None = None
        self.route: RouteStateMsg | None = None
        self._handlers = {
            "camera/calibration": self.calibration,
            "tracker/matches": self.matches_msg,
            "controller/state": self.state,
            "base/cmd_vel": self.command,
            "base/odom": self.odometry,
            "sim/pose": self.true_pose,
            "route/state": self.route_state,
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
        return [(self.topic("tracker"), tracker_row(msg))]

    def state(self, msg: ControllerStateMsg) -> list:
        self.phase = msg.phase
        return [(self.topic("controller"), controller_row(msg))]

    def command(self, msg: TwistMsg) -> list:
        return [(self.topic("command"), command_row(msg))]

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
        return [(self.topic("tf"), tf), (self.topic("odometry"), odometry_row(msg))]

    def true_pose(self, msg: PoseMsg) -> list:
        self.truth.add(msg.x, msg.y)
        return []

    def route_state(self, msg: RouteStateMsg) -> list:
        self.route = msg
        return [(self.topic("route"), route_row(msg))]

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
        if self.opt.route_keys:
            ents.append(self._route_entity(ts))
        return [(self.topic("scene"), fg.SceneUpdate(entities=ents))]

    def _route_entity(self, ts) -> fg.SceneEntity:
        """The route's keys in the world frame: a line through them, an arrow at each (its
        heading), green behind the key being servoed to, grey ahead, the current one
        yellow and larger (all grey before the route node has said where it is)."""
        keys = self.opt.route_keys
        at = self.route.key if self.route is not None else -1
        arrows = []
        for i, (x, y, th) in enumerate(keys):
            big = i == at
            arrows.append(
                fg.ArrowPrimitive(
                    pose=fg.Pose(position=fg.Vector3(x=x, y=y, z=0.05), orientation=_quat_z(th)),
                    shaft_length=0.3 if big else 0.15,
                    shaft_diameter=0.04 if big else 0.02,
                    head_length=0.12 if big else 0.06,
                    head_diameter=0.1 if big else 0.05,
                    color=YELLOW if big else GREEN if i < at else GREY,
                )
            )
        line = fg.LinePrimitive(
            type=fg.LinePrimitiveLineType.LineStrip,
            thickness=0.01,
            color=GREY,
            points=[fg.Point3(x=x, y=y, z=0.02) for x, y, _ in keys],
        )
        return fg.SceneEntity(
            timestamp=ts, frame_id="world", id=f"{self.robot}/route", arrows=arrows, lines=[line]
        )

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
        ann = image_annotations(self.camera, m, self.phase, self.opt.max_conics)
        return [(self.topic("camera/annotations"), ann)]
