"""The one CDR codec of the ROS 2 side, over rosbags' type store (``Stores.LATEST``): the
bytes rclpy's ``serialize_message`` gives, with their 4-byte encapsulation header
(``00 01 00 00``, little-endian), and no ROS installed. Byte for byte but for alignment
padding: rosbags writes zeros there, rclpy (Fast CDR) leaves what was in memory, so two
rclpy serialisations of one message may differ; each side decodes the other's bytes.

``encode(typename, msg) -> bytes`` and ``decode(typename, data) -> msg`` (a rosbags message
object); their errors are a :class:`~episervo.errors.MessageError` naming the type and what
was wrong. Type names are ROS 2's (``geometry_msgs/msg/Twist``; ``geometry_msgs/Twist`` is
taken too). Constructors and readers of the types the drivers, the bag export and the bag
import use:

- time: :func:`time_msg` (s -> builtin_interfaces/Time), :func:`time_from_ns`, :func:`time_s`,
  :func:`time_ns`; :func:`header` (stamp, frame id);
- commands: :func:`twist`, :func:`twist_stamped` (stamp, frame id), :func:`read_twist`
  (either one -> (vx m/s, vy m/s, omega rad/s));
- odometry: :func:`odometry`, :func:`read_odometry` (pose x, y, yaw from the quaternion,
  the twist in the child frame: an :class:`OdometryReading`);
- images: :func:`image` (gray (H, W) uint8 -> mono8, or (H, W, 3) -> bgr8/rgb8),
  :func:`read_image` (mono8, rgb8, bgr8 -> (H, W) uint8 gray; another encoding, e.g.
  16UC1, refused by name), :func:`compressed_image` / :func:`read_compressed_image`
  (png, jpeg through OpenCV);
- frames: :func:`transform`, :func:`tf_message`, :func:`yaw_quaternion`,
  :func:`quaternion_yaw`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ..errors import MessageError

TIME = "builtin_interfaces/msg/Time"
HEADER = "std_msgs/msg/Header"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

#: the image encodings :func:`read_image` takes (8 bits a channel)
IMAGE_ENCODINGS = ("mono8", "rgb8", "bgr8")
#: the CompressedImage formats :func:`compressed_image` writes
COMPRESSED_FORMATS = ("png", "jpeg")

_NS = 1_000_000_000


@functools.cache
def typestore():
    """rosbags' type store of the newest ROS 2 distribution (built once)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.LATEST)


def full_name(typename: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (a full name unchanged)."""
    parts = typename.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else typename


def msg_class(typename: str) -> type:
    """The rosbags class of ``typename`` (MessageError for a type it does not know)."""
    name = full_name(typename)
    try:
        return typestore().types[name]
    except KeyError:
        raise MessageError("no such ROS 2 message type", typename) from None


def encode(typename: str, msg: Any) -> bytes:
    """``msg`` (a rosbags object of ``typename``) as CDR bytes, encapsulation header
    included: what rclpy's ``serialize_message`` gives."""
    name = full_name(typename)
    msg_class(name)
    got = getattr(msg, "__msgtype__", type(msg).__name__)
    if got != name:
        raise MessageError(f"cannot encode a {got} as this type", name)
    try:
        return bytes(typestore().serialize_cdr(msg, name))
    except Exception as exc:  # struct.error, SerdeError, TypeError: a field of a wrong type
        raise MessageError(f"cannot encode: {exc}", name) from None


def decode(typename: str, data: bytes | bytearray | memoryview) -> Any:
    """The rosbags object of ``typename`` that CDR ``data`` holds (header included)."""
    name = full_name(typename)
    msg_class(name)
    raw = bytes(data)
    if len(raw) < 4:
        raise MessageError(f"{len(raw)} bytes: shorter than the CDR header", name)
    if raw[0] != 0 or raw[1] not in (0, 1):
        raise MessageError(f"not a CDR payload (header {raw[:4].hex(' ')})", name)
    try:
        return typestore().deserialize_cdr(raw, name)
    except Exception as exc:  # SerdeError, struct.error, UnicodeDecodeError...
        raise MessageError(f"cannot decode {len(raw)} bytes: {exc}", name) from None


# --- time and header --------------------------------------------------------------------


def time_msg(t: Any) -> Any:
    """builtin_interfaces/Time of ``t``: seconds (a float or an int, e.g. epoch seconds),
    or a Time already (returned as it is; :func:`time_from_ns` makes one to the ns)."""
    if hasattr(t, "nanosec"):
        return t
    t = float(t)
    if not math.isfinite(t):
        raise MessageError(f"a stamp must be finite, got {t}", TIME)
    sec = math.floor(t)
    nsec = round((t - sec) * _NS)
    if nsec >= _NS:
        sec, nsec = sec + 1, nsec - _NS
    return msg_class(TIME)(sec=int(sec), nanosec=int(nsec))


def time_from_ns(ns: int) -> Any:
    """builtin_interfaces/Time of ``ns`` nanoseconds (e.g. since the epoch)."""
    sec, nsec = divmod(int(ns), _NS)
    return msg_class(TIME)(sec=sec, nanosec=nsec)


def time_ns(stamp: Any) -> int:
    """A builtin_interfaces/Time (or a message with a header) as nanoseconds."""
    stamp = getattr(getattr(stamp, "header", None), "stamp", stamp)
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def time_s(stamp: Any) -> float:
    """A builtin_interfaces/Time (or a message with a header) as seconds."""
    return time_ns(stamp) / _NS


def header(t: Any, frame_id: str = "") -> Any:
    """std_msgs/Header: stamp ``t`` (s, or a Time: :func:`time_msg`), ``frame_id``."""
    return msg_class(HEADER)(stamp=time_msg(t), frame_id=frame_id)


# --- commands ---------------------------------------------------------------------------


def _vector3(x: float, y: float, z: float) -> Any:
    return msg_class("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def twist(vx: float, vy: float, omega: float) -> Any:
    """geometry_msgs/Twist of a planar velocity (robot frame: m/s forward, left; rad/s)."""
    return msg_class(TWIST)(linear=_vector3(vx, vy, 0.0), angular=_vector3(0.0, 0.0, omega))


def twist_stamped(vx: float, vy: float, omega: float, t: Any, frame_id: str) -> Any:
    """geometry_msgs/TwistStamped: :func:`twist` with a header (stamp s or a Time, frame id)."""
    return msg_class(TWIST_STAMPED)(header=header(t, frame_id), twist=twist(vx, vy, omega))


def read_twist(msg: Any) -> tuple[float, float, float]:
    """(vx m/s, vy m/s, omega rad/s) of a Twist or a TwistStamped."""
    tw = getattr(msg, "twist", msg)
    return float(tw.linear.x), float(tw.linear.y), float(tw.angular.z)


# --- frames -----------------------------------------------------------------------------


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` rad about +z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def quaternion_yaw(q: Any) -> float:
    """The rotation about +z (rad, in (-pi, pi]) of a quaternion (an object with x, y, z, w;
    its roll and pitch ignored)."""
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _pose(x: float, y: float, yaw: float) -> Any:
    qx, qy, qz, qw = yaw_quaternion(yaw)
    return msg_class("geometry_msgs/msg/Pose")(
        position=msg_class("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0),
        orientation=msg_class("geometry_msgs/msg/Quaternion")(x=qx, y=qy, z=qz, w=qw),
    )


def transform(t: Any, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
    """geometry_msgs/TransformStamped: ``child`` at planar pose (x m, y m, yaw rad) in
    ``parent``, stamp ``t`` (s, or a Time)."""
    qx, qy, qz, qw = yaw_quaternion(yaw)
    tf = msg_class("geometry_msgs/msg/Transform")(
        translation=_vector3(x, y, 0.0),
        rotation=msg_class("geometry_msgs/msg/Quaternion")(x=qx, y=qy, z=qz, w=qw),
    )
    return msg_class(TRANSFORM_STAMPED)(
        header=header(t, parent), child_frame_id=child, transform=tf
    )


def tf_message(transforms: list[Any]) -> Any:
    """tf2_msgs/TFMessage of :func:`transform` results."""
    return msg_class(TF_MESSAGE)(transforms=list(transforms))


# --- odometry ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class OdometryReading:
    """What a nav_msgs/Odometry says of a planar base: stamp (epoch s), pose (x m, y m, yaw
    rad) of ``child_frame_id`` in ``frame_id``, velocity in the child frame (m/s, rad/s)."""

    t: float
    x: float
    y: float
    yaw: float
    vx: float
    vy: float
    omega: float
    frame_id: str
    child_frame_id: str

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.yaw


def odometry(
    t: Any,
    x: float,
    y: float,
    yaw: float,
    vx: float = 0.0,
    vy: float = 0.0,
    omega: float = 0.0,
    *,
    frame_id: str = "odom",
    child_frame_id: str = "base_link",
) -> Any:
    """nav_msgs/Odometry of a planar base (zero covariances)."""
    cov = np.zeros(36, dtype=np.float64)
    return msg_class(ODOMETRY)(
        header=header(t, frame_id),
        child_frame_id=child_frame_id,
        pose=msg_class("geometry_msgs/msg/PoseWithCovariance")(
            pose=_pose(x, y, yaw), covariance=cov
        ),
        twist=msg_class("geometry_msgs/msg/TwistWithCovariance")(
            twist=twist(vx, vy, omega), covariance=cov.copy()
        ),
    )


def read_odometry(msg: Any) -> OdometryReading:
    """The planar reading of a nav_msgs/Odometry."""
    p = msg.pose.pose
    vx, vy, omega = read_twist(msg.twist.twist)
    return OdometryReading(
        t=time_s(msg.header.stamp),
        x=float(p.position.x),
        y=float(p.position.y),
        yaw=quaternion_yaw(p.orientation),
        vx=vx,
        vy=vy,
        omega=omega,
        frame_id=msg.header.frame_id,
        child_frame_id=msg.child_frame_id,
    )


# --- images -----------------------------------------------------------------------------


def image(pixels: np.ndarray, t: Any, frame_id: str = "camera", encoding=None) -> Any:
    """sensor_msgs/Image of (H, W) uint8 (mono8) or (H, W, 3) uint8 (``encoding`` bgr8, the
    default, or rgb8: the channel order of ``pixels``)."""
    a = np.ascontiguousarray(pixels)
    if a.dtype != np.uint8 or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
        raise MessageError(f"an image is (H, W) or (H, W, 3) uint8, got {a.dtype} {a.shape}", IMAGE)
    enc = encoding or ("mono8" if a.ndim == 2 else "bgr8")
    if enc not in IMAGE_ENCODINGS or (enc == "mono8") != (a.ndim == 2):
        raise MessageError(f"encoding {enc!r} does not fit a {a.shape} array", IMAGE)
    h, w = a.shape[:2]
    return msg_class(IMAGE)(
        header=header(t, frame_id),
        height=h,
        width=w,
        encoding=enc,
        is_bigendian=0,
        step=w * (1 if a.ndim == 2 else 3),
        data=a.reshape(-1),
    )


def read_image(msg: Any) -> np.ndarray:
    """(H, W) uint8 gray of a sensor_msgs/Image in mono8, rgb8 or bgr8 (rows padded to
    ``step`` taken); any other encoding, or data of the wrong length, a MessageError saying
    which."""
    enc = msg.encoding
    if enc not in IMAGE_ENCODINGS:
        raise MessageError(
            f"encoding {enc!r} not supported (takes {', '.join(IMAGE_ENCODINGS)})", IMAGE
        )
    ch = 1 if enc == "mono8" else 3
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < w * ch or data.size < step * h:
        raise MessageError(
            f"{enc} {w}x{h} with step {step} does not fit {data.size} bytes of data", IMAGE
        )
    rows = data[: step * h].reshape(h, step)[:, : w * ch]
    if ch == 1:
        return np.ascontiguousarray(rows)
    code = cv2.COLOR_RGB2GRAY if enc == "rgb8" else cv2.COLOR_BGR2GRAY
    return cv2.cvtColor(rows.reshape(h, w, 3), code)


def compressed_image(pixels: np.ndarray, t: Any, frame_id: str = "camera", fmt: str = "png") -> Any:
    """sensor_msgs/CompressedImage (``fmt`` png or jpeg) of (H, W) or (H, W, 3) uint8."""
    if fmt not in COMPRESSED_FORMATS:
        raise MessageError(f"format {fmt!r} not one of {COMPRESSED_FORMATS}", COMPRESSED_IMAGE)
    ok, buf = cv2.imencode(".png" if fmt == "png" else ".jpg", np.ascontiguousarray(pixels))
    if not ok:
        raise MessageError(f"OpenCV cannot encode a {pixels.shape} image", COMPRESSED_IMAGE)
    return msg_class(COMPRESSED_IMAGE)(
        header=header(t, frame_id), format=fmt, data=np.asarray(buf, dtype=np.uint8).reshape(-1)
    )


def read_compressed_image(msg: Any) -> np.ndarray:
    """(H, W) uint8 gray of a sensor_msgs/CompressedImage (whatever OpenCV decodes: png,
    jpeg...); data OpenCV cannot decode, a MessageError."""
    data = np.asarray(msg.data, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    if img is None:
        raise MessageError(
            f"cannot decode {data.size} bytes of format {msg.format!r}", COMPRESSED_IMAGE
        )
    return img
