"""Recordings as rosbag2 folders and back: ``episervo export ros2`` and ``episervo import
ros2`` (docs/recording.md, "ROS 2 bags").

:func:`export_ros2` writes a rosbag2 folder (``metadata.yaml`` and one MCAP file with
``ros2msg`` schemas and ``cdr`` messages) through rosbags' rosbag2 writer and its MCAP
storage. Key ``episervo/<robot>/<rest>`` becomes topic ``/<robot>/<rest>``; each message's
bag time is when the recorder received it:

- images (``episervo.Image``; H.264 frames decoded) -> ``sensor_msgs/Image`` (mono8, bgr8,
  frame ``camera``); ``episervo.CompressedImage`` -> ``sensor_msgs/CompressedImage`` with the
  recorded PNG or JPEG bytes;
- ``base/cmd_vel`` -> ``geometry_msgs/TwistStamped`` (frame ``base_link``);
- ``base/odom`` -> ``nav_msgs/Odometry`` (``odom`` -> ``base_link``), and its transform on
  ``/tf``;
- ``sim/pose`` (the true pose) -> ``nav_msgs/Odometry`` on ``/<robot>/ground_truth``
  (``world`` -> ``base_link``, as Gazebo's ground-truth plugin gives it), and on ``/tf``
  ``world`` -> ``odom`` such that world -> odom -> base_link is the true pose (a tf tree has
  one parent per frame; without odometry, ``world`` -> ``base_link`` itself). With several
  robots in one recording, each robot's frames are prefixed ``<robot>/``;
- every other episervo message -> its ``episervo_msgs`` type (:mod:`.msgdefs`); payloads
  without a known schema are left out and counted.

The reverse, a bag into a recording, is :mod:`.bag_import`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, MessageError
from ..messages import (
    BY_SCHEMA,
    CompressedImageMsg,
    CompressedVideoMsg,
    ImageMsg,
    OdometryMsg,
    PoseMsg,
    TwistMsg,
)
from ..recording import ReadResult, iter_recording, set_info
from . import cdr, msgdefs

CAMERA_FRAME, BASE_FRAME, ODOM_FRAME, WORLD_FRAME = "camera", "base_link", "odom", "world"
TF_TOPIC = "/tf"
GROUND_TRUTH = "ground_truth"


def ros_topic(key: str) -> str:
    """The topic of a key: ``episervo/sim/camera/image`` -> ``/sim/camera/image`` (a
    character a ROS 2 name may not hold becomes ``_``)."""
    rest = key.split("/", 1)[1] if key.startswith("episervo/") else key
    tokens = [
        "".join(c if c.isalnum() or c == "_" else "_" for c in t) for t in rest.split("/") if t
    ]
    return "/" + "/".join(t if not t[0].isdigit() else "_" + t for t in tokens)


def _robot_of(key: str) -> str:
    parts = key.split("/")
    return parts[1] if len(parts) > 2 and parts[0] == "episervo" else ""


def offered_qos(typename: str):
    """The QoS a topic is offered with (what ``ros2 bag play`` publishes it with), as ROS
    drivers offer them and episervo's ROS 2 drivers expect: images sensor-data (best effort,
    the last 5), everything else reliable (the last 10); volatile; the rest the defaults."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    image = typename in (cdr.IMAGE, cdr.COMPRESSED_IMAGE)
    unset = QosTime(0, 0)  # rmw's "unspecified": the default (none)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=5 if image else 10,
        reliability=QosReliability.BEST_EFFORT if image else QosReliability.RELIABLE,
        durability=QosDurability.VOLATILE,
        deadline=unset,
        lifespan=unset,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=unset,
        avoid_ros_namespace_conventions=False,
    )


class _BagOut:
    """A rosbag2 writer with one connection per (topic, type), made at its first message."""

    def __init__(self, out: Path):
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        self.store = msgdefs.register()
        self.writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
        # zstd chunks, as the recording's: MCAP readers decompress them themselves
        self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.writer.open()
        self.conns: dict[tuple[str, str], Any] = {}
        self.counts: dict[str, dict] = {}

    def write(self, topic: str, typename: str, msg: Any, t_ns: int) -> None:
        conn = self.conns.get((topic, typename))
        if conn is None:
            qos = [offered_qos(typename)]
            conn = self.writer.add_connection(
                topic, typename, typestore=self.store, offered_qos_profiles=qos
            )
            self.conns[(topic, typename)] = conn
            self.counts[topic] = {"type": typename, "count": 0}
        self.writer.write(conn, t_ns, cdr.encode(typename, msg))
        self.counts[topic]["count"] += 1

    def close(self) -> None:
        self.writer.close()


@dataclass(kw_only=True)
class _Exporter:
    """The conversion of one recording's messages (module docstring: the mapping)."""

    bag: _BagOut
    prefixed: bool  # several robots: frame ids "<robot>/base_link"
    odom: dict  # robot -> its latest odometry pose (x, y, theta)
    videos: dict  # key -> VideoDecoder
    skipped: dict  # key -> messages left out

    def frame(self, robot: str, name: str) -> str:
        return f"{robot}/{name}" if self.prefixed and robot else name

    def one(self, key: str, schema: str, t_ns: int, data: bytes) -> None:
        cls = BY_SCHEMA.get(schema)
        if cls is None:
            self.skipped[key] = self.skipped.get(key, 0) + 1
            return
        try:
            self._convert(key, cls.decode(data), t_ns)
        except MessageError:  # undecodable, or a video frame before its keyframe
            self.skipped[key] = self.skipped.get(key, 0) + 1

    def _convert(self, key: str, m: Any, t_ns: int) -> None:
        topic, robot = ros_topic(key), _robot_of(key)
        if isinstance(m, CompressedVideoMsg):
            m = self._video_frame(key, m)
        if isinstance(m, ImageMsg):
            img = cdr.image(m.to_array(), m.stamp, self.frame(robot, CAMERA_FRAME))
            self.bag.write(topic, cdr.IMAGE, img, t_ns)
        elif isinstance(m, CompressedImageMsg):
            c = cdr.msg_class(cdr.COMPRESSED_IMAGE)(
                header=cdr.header(m.stamp, self.frame(robot, CAMERA_FRAME)),
                format=m.format,
                data=np.frombuffer(m.data, np.uint8).copy(),
            )
            self.bag.write(topic, cdr.COMPRESSED_IMAGE, c, t_ns)
        elif isinstance(m, TwistMsg):
            tw = cdr.twist_stamped(m.vx, m.vy, m.omega, m.stamp, self.frame(robot, BASE_FRAME))
            self.bag.write(topic, cdr.TWIST_STAMPED, tw, t_ns)
        elif isinstance(m, OdometryMsg):
            self._odometry(topic, robot, m, t_ns)
        elif isinstance(m, PoseMsg):
            self._true_pose(robot, m, t_ns)
        else:
            self.bag.write(topic, msgdefs.ros_typename(type(m)), msgdefs.to_ros(m), t_ns)

    def _odometry(self, topic: str, robot: str, m: OdometryMsg, t_ns: int) -> None:
        base, odom = self.frame(robot, BASE_FRAME), self.frame(robot, ODOM_FRAME)
        o = cdr.odometry(
            m.stamp, m.x, m.y, m.theta, m.vx, m.vy, m.omega, frame_id=odom, child_frame_id=base
        )
        self.bag.write(topic, cdr.ODOMETRY, o, t_ns)
        self.odom[robot] = (m.x, m.y, m.theta)
        self._tf(cdr.transform(m.stamp, odom, base, m.x, m.y, m.theta), t_ns)

    def _true_pose(self, robot: str, m: PoseMsg, t_ns: int) -> None:
        """The true pose on ground_truth, and world -> odom on /tf (the newest odometry's:
        in a simulated run the same frame's), or world -> base_link without odometry."""
        base, world = self.frame(robot, BASE_FRAME), WORLD_FRAME
        gt = cdr.odometry(m.stamp, m.x, m.y, m.theta, frame_id=world, child_frame_id=base)
        self.bag.write(
            f"/{robot}/{GROUND_TRUTH}" if robot else f"/{GROUND_TRUTH}", cdr.ODOMETRY, gt, t_ns
        )
        o = self.odom.get(robot)
        if o is None:
            tf = cdr.transform(m.stamp, world, base, m.x, m.y, m.theta)
        else:
            xyt = world_odom((m.x, m.y, m.theta), o)
            tf = cdr.transform(m.stamp, world, self.frame(robot, ODOM_FRAME), *xyt)
        self._tf(tf, t_ns)

    def _tf(self, transform: Any, t_ns: int) -> None:
        self.bag.write(TF_TOPIC, cdr.TF_MESSAGE, cdr.tf_message([transform]), t_ns)

    def _video_frame(self, key: str, m: CompressedVideoMsg) -> ImageMsg:
        from ..video import VideoDecoder

        dec = self.videos.get(key)
        if dec is None:
            dec = self.videos[key] = VideoDecoder()
        return dec.decode(m)


def world_odom(world_base, odom_base) -> tuple[float, float, float]:
    """The odom frame in the world (x m, y m, theta rad) from the base's pose in each:
    world_T_odom = world_T_base * inverse(odom_T_base)."""
    xw, yw, tw = world_base
    xo, yo, to = odom_base
    th = tw - to
    c, s = math.cos(th), math.sin(th)
    return xw - (c * xo - s * yo), yw - (s * xo + c * yo), math.atan2(math.sin(th), math.cos(th))


def export_ros2(parts: Sequence[str | Path], out_dir: str | Path) -> dict:
    """Write the recording ``parts`` (one file or a split set) as the rosbag2 folder
    ``out_dir``, which must not exist. Returns what was written: messages, topics (each its
    type and count), skipped (key -> messages left out), complete (the recording read
    whole), truncated (why not)."""
    out = Path(out_dir)
    if out.exists():
        raise ConfigError("exists; give a folder name that does not", str(out))
    if not out.parent.is_dir():
        raise ConfigError(f"the folder {out.parent} does not exist (create it first)", str(out))
    robots = {_robot_of(k) for k in set_info(list(parts))["channels"]} - {""}
    bag = _BagOut(out)
    ex = _Exporter(bag=bag, prefixed=len(robots) > 1, odom={}, videos={}, skipped={})
    status = ReadResult()
    try:
        for key, schema, t_ns, _, data in iter_recording(list(parts), False, status):
            ex.one(key, schema, t_ns, data)
    finally:
        bag.close()
    return {
        "messages": sum(c["count"] for c in bag.counts.values()),
        "topics": bag.counts,
        "skipped": ex.skipped,
        "complete": status.complete,
        "truncated": status.truncated_reason,
    }
