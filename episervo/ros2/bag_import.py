"""A ROS 2 bag of a panoramic camera as an episervo recording: ``episervo import ros2``
(docs/recording.md, "ROS 2 bags"), the reverse of :mod:`.bag`.

:func:`import_ros2` reads a rosbag2 folder (a real robot's, or one ``export ros2`` wrote)
with rosbags' reader and writes a recording that ``rerun`` and ``report`` read, on keys
``episervo/<robot>/...``: the calibration (a file, or the bag's
``episervo_msgs/Calibration``) on ``camera/calibration``; the camera's images (mono8, rgb8,
bgr8 or compressed, as gray) on ``camera/image``; the desired image (an image file, or an
Image topic) on ``tracker/desired``; commands (Twist or TwistStamped) on ``base/cmd_vel``;
odometry on ``base/odom`` and the true pose (nav_msgs/Odometry) on ``sim/pose`` when the bag
has them; every ``episervo_msgs`` message as it was (its topic without the robot's
namespace as the key's tail).

Frames are numbered in the bag's order; in an exported bag a frame takes the seq of the
tracker's matches of the same stamp, so its matches, states and commands still answer it.
A TwistStamped answers the frame of its stamp (episervo's controller stamps a command with
its frame's), a Twist the newest frame before it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError, MessageError
from ..messages import CalibrationMsg, ImageMsg, MatchesMsg, OdometryMsg, PoseMsg, TwistMsg
from ..recording import McapRecorder
from . import cdr, msgdefs
from .bag import GROUND_TRUTH


@dataclass(frozen=True, kw_only=True)
class ImportOptions:
    """What ``import ros2`` reads from a bag. image_topic: the panoramic camera's
    sensor_msgs/Image or CompressedImage. calibration: its calibration file (None: the
    bag's episervo_msgs/Calibration). desired: the desired image as an image file, or
    desired_topic (an Image topic; default: one ending in ``tracker/desired``). cmd_topic,
    odom_topic, ground_truth_topic: commands (Twist or TwistStamped), odometry and the true
    pose (nav_msgs/Odometry); None: the one topic of that type ending in ``cmd_vel``,
    ``odom``, ``ground_truth``, if there is one; "" for none. robot: the recording's robot
    name (None: the one in the bag's episervo_msgs topics, else "robot")."""

    image_topic: str
    calibration: str | Path | None = None
    desired: str | Path | None = None
    desired_topic: str | None = None
    cmd_topic: str | None = None
    odom_topic: str | None = None
    ground_truth_topic: str | None = None
    robot: str | None = None


_IMAGES = (cdr.IMAGE, cdr.COMPRESSED_IMAGE)
_TWISTS = (cdr.TWIST, cdr.TWIST_STAMPED)


def _namespace(topic: str) -> str:
    """``/t/camera/image`` -> ``/t/`` (a robot's topics in an exported bag); ``/image`` -> ``/``."""
    parts = topic.strip("/").split("/")
    return f"/{parts[0]}/" if len(parts) > 1 else "/"


def _one(found: list[str], ns: str) -> str | None:
    """The one of ``found``, or the one of them under ``ns``; None if not one."""
    if len(found) > 1:
        found = [t for t in found if t.startswith(ns)]
    return found[0] if len(found) == 1 else None


def _topic(topics: dict, given: str | None, types: tuple, suffix: str, src: str, what: str, ns="/"):
    """The topic to read for ``what``: the one given (checked), else the one topic of
    ``types`` whose name ends in ``suffix``, or the one of them under ``ns`` (the camera's
    namespace); None when there is not one."""
    if given == "":
        return None
    if given is not None:
        if given not in topics:
            from ..suggest import did_you_mean

            listed = ", ".join(f"{t} ({v})" for t, v in sorted(topics.items()))
            raise ConfigError(
                f"no topic {given} for the {what}{did_you_mean(given, topics)}; "
                f"the bag has {listed or 'no topics'}",
                src,
            )
        if topics[given] not in types:
            raise ConfigError(
                f"topic {given} is {topics[given]}; the {what} must be {' or '.join(types)}", src
            )
        return given
    return _one([t for t, v in topics.items() if v in types and t.endswith(suffix)], ns)


def _open_bag(bag_dir: Path):
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    if not (bag_dir / "metadata.yaml").is_file():
        raise ConfigError("not a rosbag2 folder (no metadata.yaml)", str(bag_dir))
    reader = Reader(bag_dir)
    try:
        reader.open()
    except ReaderError as exc:
        raise ConfigError(f"cannot read the bag: {exc}", str(bag_dir)) from None
    return reader


@dataclass(kw_only=True)
class _Importer:
    """The conversion of one bag's messages into a recording (:func:`import_ros2`)."""

    rec: McapRecorder
    src: str
    robot: str
    calib: CalibrationMsg
    roles: dict  # topic -> "image" | "desired" | "cmd" | "odom" | "truth" | "episervo"
    seq_of: dict  # stamp ns -> frame seq (an exported bag's matches)
    counts: dict
    last_seq: int = -1  # the newest frame's seq: a Twist without a stamp answers it
    next_seq: int = 0

    def key(self, rest: str) -> str:
        return f"episervo/{self.robot}/{rest}"

    def one(self, topic: str, typename: str, t_ns: int, raw: bytes) -> None:
        role = self.roles.get(topic)
        if role is None:
            return
        try:
            m = cdr.decode(typename, raw)
        except MessageError:
            self.counts["undecodable"] += 1
            return
        if role in ("image", "desired"):
            self._image(role, topic, typename, m, t_ns)
        elif role == "cmd":
            vx, vy, om = cdr.read_twist(m)
            stamp = cdr.time_ns(m) if typename == cdr.TWIST_STAMPED else t_ns
            seq = self.seq_of.get(stamp, self.last_seq)
            self._put("base/cmd_vel", TwistMsg(stamp / 1e9, seq, vx, vy, om), t_ns)
        elif role in ("odom", "truth"):
            o = cdr.read_odometry(m)
            n = self.counts[role]
            if role == "odom":
                msg: Any = OdometryMsg(
                    stamp=o.t, seq=n, x=o.x, y=o.y, theta=o.yaw, vx=o.vx, vy=o.vy,
                    omega=o.omega, estop=False, timed_out=False,
                )  # fmt: skip
                self._put("base/odom", msg, t_ns)
            else:
                self._put("sim/pose", PoseMsg(o.t, n, o.x, o.y, o.yaw), t_ns)
        else:
            cls = msgdefs.by_typename()[typename]
            try:  # checked as every receiver checks it
                msg = cls.decode(msgdefs.from_ros(m, cls).encode())
            except (MessageError, ValueError):
                self.counts["undecodable"] += 1
                return
            self._put(topic.strip("/").split("/", 1)[-1], msg, t_ns)

    def _image(self, role: str, topic: str, typename: str, m: Any, t_ns: int) -> None:
        if typename == cdr.IMAGE and m.encoding not in cdr.IMAGE_ENCODINGS:
            raise ConfigError(  # what the tracker cannot use: no recording
                f"{topic}: image encoding {m.encoding!r} not supported (episervo takes "
                f"{', '.join(cdr.IMAGE_ENCODINGS)}, or a CompressedImage)",
                self.src,
            )
        try:
            img = cdr.read_image(m) if typename == cdr.IMAGE else cdr.read_compressed_image(m)
        except MessageError:  # data that does not fit its size, or does not decode
            self.counts["undecodable"] += 1
            return
        h, w = img.shape
        if (w, h) != (self.calib.width, self.calib.height):
            raise ConfigError(
                f"{topic}: images are {w}x{h}, the calibration is "
                f"{self.calib.width}x{self.calib.height}",
                self.src,
            )
        stamp = cdr.time_ns(m)
        if role == "desired":
            self._put("tracker/desired", ImageMsg.from_array(img, stamp / 1e9, -1), t_ns)
            return
        seq = self.seq_of.setdefault(stamp, self.next_seq)  # a repeated stamp: its frame
        self.last_seq, self.next_seq = seq, max(self.next_seq, seq + 1)
        self._put("camera/image", ImageMsg.from_array(img, stamp / 1e9, seq), t_ns)

    def _put(self, rest: str, msg: Any, t_ns: int) -> None:
        self.rec.write(self.key(rest), msg.encode(), t_ns)
        role = _KINDS.get(rest, "episervo")
        self.counts[role] = self.counts.get(role, 0) + 1


#: the key tails the counts of an import name apart (all others: "episervo")
_KINDS = {
    "camera/image": "image",
    "camera/calibration": "calibration",
    "tracker/desired": "desired",
    "base/cmd_vel": "cmd",
    "base/odom": "odom",
    "sim/pose": "truth",
}


def _calibration(opts: ImportOptions, reader, topics: dict, src: str, ns: str):
    """The calibration message, and the bag's calibration topic (under the camera's
    namespace ``ns``) to leave out ("" none)."""
    name = msgdefs.ros_typename(CalibrationMsg)
    bag_cal = _one([t for t, v in topics.items() if v == name], ns) or ""
    if opts.calibration is not None:
        from ..camera import load_calibration

        cam = load_calibration(opts.calibration)
        return CalibrationMsg.from_camera(cam, 0.0), bag_cal
    conns = [c for c in reader.connections if c.topic == bag_cal]
    for c, _, raw in reader.messages(connections=conns) if conns else ():  # []: every one
        m = cdr.decode(c.msgtype, raw)
        return msgdefs.from_ros(m, CalibrationMsg), c.topic
    raise ConfigError(
        "the bag holds no episervo_msgs/Calibration: give the camera's --calibration FILE", src
    )


def _seqs(reader, roles: dict) -> dict[int, int]:
    """stamp ns -> seq of the frames an exported bag's episervo_msgs/Matches name (those
    read: the camera's robot's)."""
    name = msgdefs.ros_typename(MatchesMsg)
    conns = [c for c in reader.connections if c.msgtype == name and c.topic in roles]
    out: dict[int, int] = {}
    for c, _, raw in reader.messages(connections=conns) if conns else ():
        m = cdr.decode(name, raw)
        if m.seq >= 0:
            out.setdefault(cdr.time_ns(m.header.stamp), int(m.seq))
    return out


def _roles(opts: ImportOptions, topics: dict, src: str, skip: str) -> dict[str, str]:
    """topic -> what it is read as (:class:`_Importer`); of several candidates, those under
    the camera's namespace (an exported bag of several robots)."""
    ns = _namespace(opts.image_topic)
    roles = {_topic(topics, opts.image_topic, _IMAGES, "", src, "images"): "image"}
    pick = (
        ("desired", opts.desired_topic, _IMAGES, "tracker/desired", "desired image"),
        ("cmd", opts.cmd_topic, _TWISTS, "cmd_vel", "commands"),
        ("odom", opts.odom_topic, (cdr.ODOMETRY,), "odom", "odometry"),
        ("truth", opts.ground_truth_topic, (cdr.ODOMETRY,), GROUND_TRUTH, "true pose"),
    )
    for role, given, types, suffix, what in pick:
        if role == "desired" and opts.desired is not None:
            continue
        t = _topic(topics, given, types, suffix, src, what, ns)
        if t is not None and t not in roles:
            roles[t] = role
    own = msgdefs.by_typename()
    mine = [t for t, v in topics.items() if v in own and t != skip and t not in roles]
    if any(t.startswith(ns) for t in mine):
        mine = [t for t in mine if t.startswith(ns)]
    roles.update(dict.fromkeys(mine, "episervo"))
    return roles


def _robot(opts: ImportOptions, roles: dict, cal_topic: str) -> str:
    """--robot, else the namespace of the bag's episervo_msgs topics (an exported bag's
    robot), else "robot"."""
    if opts.robot:
        return opts.robot
    own = [t for t, r in roles.items() if r == "episervo"] + ([cal_topic] if cal_topic else [])
    names = {t.strip("/").split("/")[0] for t in own}
    return names.pop() if len(names) == 1 else "robot"


def import_ros2(bag_dir: str | Path, out: str | Path, opts: ImportOptions) -> dict:
    """Write the episervo recording ``out`` from the rosbag2 folder ``bag_dir``
    (:class:`ImportOptions`: which topics). A bad input (a missing topic, an image encoding
    episervo cannot use, images of another size than the calibration) is a ConfigError in
    one line and no file is left. Returns the counts by kind, the topics read and notes."""
    bag_dir, out = Path(bag_dir), Path(out)
    src = str(bag_dir)
    if out.exists():
        raise ConfigError("exists; give another name", str(out))
    msgdefs.register()  # the codec decodes episervo_msgs from here on
    reader = _open_bag(bag_dir)
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        _topic(topics, opts.image_topic, _IMAGES, "", src, "images")  # named first if wrong
        calib, cal_topic = _calibration(opts, reader, topics, src, _namespace(opts.image_topic))
        roles = _roles(opts, topics, src, cal_topic)
        imp = _Importer(
            rec=McapRecorder(out.with_name(out.name + ".part")),
            src=src,
            robot=_robot(opts, roles, cal_topic),
            calib=calib,
            roles=roles,
            seq_of=_seqs(reader, roles),
            counts=dict.fromkeys((*_KINDS.values(), "episervo", "undecodable"), 0),
        )
        _run_import(imp, reader, opts)
    finally:
        reader.close()
    os.replace(imp.rec.path, out)
    notes = []
    if not any(r == "desired" for r in roles.values()) and opts.desired is None:
        notes.append("no desired image (--desired FILE or --desired-topic): rerun needs one")
    return {"counts": imp.counts, "topics": roles, "robot": imp.robot, "notes": notes}


def _run_import(imp: _Importer, reader, opts: ImportOptions) -> None:
    t0 = reader.start_time
    imp._put("camera/calibration", imp.calib, t0)
    try:
        if opts.desired is not None:
            import cv2

            img = cv2.imread(str(opts.desired), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise ConfigError("cannot read the desired image", str(opts.desired))
            if img.shape != (imp.calib.height, imp.calib.width):
                raise ConfigError(
                    f"the desired image is {img.shape[1]}x{img.shape[0]}, the calibration "
                    f"is {imp.calib.width}x{imp.calib.height}",
                    str(opts.desired),
                )
            imp._put("tracker/desired", ImageMsg.from_array(img, 0.0, -1), t0)
        conns = [c for c in reader.connections if c.topic in imp.roles]
        for c, t_ns, raw in reader.messages(connections=conns):
            imp.one(c.topic, c.msgtype, t_ns, raw)
        if not imp.counts["image"]:
            raise ConfigError(f"no images on {opts.image_topic}", imp.src)
    except BaseException:
        imp.rec.close()
        imp.rec.path.unlink(missing_ok=True)
        raise
    imp.rec.close()
