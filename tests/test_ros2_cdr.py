"""episervo.ros2.cdr against rclpy's own serialisation: every type the drivers send or read
(and the bag export writes) round-trips through ``rclpy.serialization`` byte for byte, with
random field values; bad input is one MessageError naming the type."""

from __future__ import annotations

import math

import numpy as np
import pytest

from episervo.errors import MessageError
from episervo.ros2 import cdr

rclpy_ser = pytest.importorskip("rclpy.serialization")
geometry = pytest.importorskip("geometry_msgs.msg")
nav = pytest.importorskip("nav_msgs.msg")
sensor = pytest.importorskip("sensor_msgs.msg")

RCLPY_CLASS = {
    cdr.TWIST: geometry.Twist,
    cdr.TWIST_STAMPED: geometry.TwistStamped,
    cdr.ODOMETRY: nav.Odometry,
    cdr.IMAGE: sensor.Image,
    cdr.COMPRESSED_IMAGE: sensor.CompressedImage,
    cdr.TRANSFORM_STAMPED: geometry.TransformStamped,
}


def _frame_id(rng) -> str:
    n = int(rng.integers(0, 20))  # odd lengths: CDR pads strings to 4 bytes
    return "".join(rng.choice(list("abcxyz_/019"), n))


def _stamp(rng) -> float:
    return float(rng.uniform(0, 2e9))


def _samples(rng) -> list[tuple[str, object]]:
    v = rng.normal(size=6)
    h, w = (int(x) for x in rng.integers(1, 40, 2))
    gray = rng.integers(0, 256, (h, w), dtype=np.uint8)
    colour = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    return [
        (cdr.TWIST, cdr.twist(*v[:3])),
        (cdr.TWIST_STAMPED, cdr.twist_stamped(*v[:3], _stamp(rng), _frame_id(rng))),
        (
            cdr.ODOMETRY,
            cdr.odometry(
                _stamp(rng),
                *v[:2],
                float(rng.uniform(-math.pi, math.pi)),
                *v[3:],
                frame_id=_frame_id(rng),
                child_frame_id=_frame_id(rng),
            ),
        ),
        (cdr.IMAGE, cdr.image(gray, _stamp(rng), _frame_id(rng))),
        (cdr.IMAGE, cdr.image(colour, _stamp(rng), _frame_id(rng), "rgb8")),
        (cdr.IMAGE, cdr.image(colour, _stamp(rng), _frame_id(rng), "bgr8")),
        (cdr.COMPRESSED_IMAGE, cdr.compressed_image(gray, _stamp(rng), _frame_id(rng))),
        (cdr.COMPRESSED_IMAGE, cdr.compressed_image(colour, _stamp(rng), "c", "jpeg")),
        (cdr.TRANSFORM_STAMPED, cdr.transform(_stamp(rng), "odom", "base_link", *v[:3])),
    ]


def _same_but_padding(ours: bytes, theirs: bytes) -> bool:
    """Equal, but for alignment padding: rclpy (Fast CDR) leaves the bytes between a string
    and the next aligned field as they were in memory, where rosbags writes zeros. A byte
    may differ only where ours is zero up to the next 4-byte boundary of the CDR body (which
    starts after the 4-byte header): a padding slot."""
    if len(ours) != len(theirs):
        return False
    for i in range(len(ours)):
        if ours[i] != theirs[i]:
            end = i + (-(i - 4) % 4 or 4)  # the next boundary after byte i
            if any(ours[i:end]):
                return False
    return True


@pytest.mark.parametrize("seed", range(8))
def test_every_type_round_trips_through_rclpy_byte_for_byte(seed):
    """Our bytes are what rclpy reads and writes again (but for the padding rclpy does not
    clear), and rclpy's bytes decode here to the message they came from."""
    rng = np.random.default_rng(seed)
    for typename, msg in _samples(rng):
        ours = cdr.encode(typename, msg)
        assert ours[:4] == b"\x00\x01\x00\x00", typename
        theirs = rclpy_ser.serialize_message(
            rclpy_ser.deserialize_message(ours, RCLPY_CLASS[typename])
        )
        assert _same_but_padding(ours, theirs), typename
        assert cdr.encode(typename, cdr.decode(typename, theirs)) == ours, typename


def test_the_padding_check_finds_a_changed_value():
    ours = cdr.encode(cdr.TWIST_STAMPED, cdr.twist_stamped(1, 2, 3, 4.0, "ab"))
    assert _same_but_padding(ours, ours[:-1] + b"\x01") is False
    assert _same_but_padding(ours, ours[:-2]) is False


def test_readers_give_back_what_was_built():
    rng = np.random.default_rng(1)
    t = 1_766_000_000.123456789
    m = cdr.decode(
        cdr.TWIST_STAMPED,
        cdr.encode(cdr.TWIST_STAMPED, cdr.twist_stamped(0.1, -0.2, 0.3, t, "base_link")),
    )
    assert cdr.read_twist(m) == (0.1, -0.2, 0.3) and m.header.frame_id == "base_link"
    assert abs(cdr.time_s(m) - t) < 1e-6
    assert cdr.time_ns(cdr.time_from_ns(1_766_000_000_123_456_789)) == 1_766_000_000_123_456_789
    o = cdr.read_odometry(
        cdr.decode(
            cdr.ODOMETRY, cdr.encode(cdr.ODOMETRY, cdr.odometry(t, 1.5, -2.0, 3.0, 0.2, 0.1, -0.4))
        )
    )
    assert (o.x, o.y, o.vx, o.vy, o.omega) == (1.5, -2.0, 0.2, 0.1, -0.4)
    assert abs(o.yaw - 3.0) < 1e-12 and o.frame_id == "odom" and o.child_frame_id == "base_link"
    for h, w in ((1, 1), (7, 13), (33, 5)):  # odd sizes
        gray = rng.integers(0, 256, (h, w), dtype=np.uint8)
        got = cdr.read_image(cdr.decode(cdr.IMAGE, cdr.encode(cdr.IMAGE, cdr.image(gray, t))))
        assert got.shape == (h, w) and (got == gray).all()
        png = cdr.compressed_image(gray, t)
        assert (
            cdr.read_compressed_image(
                cdr.decode(cdr.COMPRESSED_IMAGE, cdr.encode(cdr.COMPRESSED_IMAGE, png))
            )
            == gray
        ).all()
        bgr = np.stack([gray, gray, gray], axis=2)
        for enc in ("rgb8", "bgr8"):
            assert (cdr.read_image(cdr.image(bgr, t, encoding=enc)) == gray).all()
    tf = cdr.tf_message([cdr.transform(t, "world", "odom", 1, 2, 0.5)])
    back = cdr.decode(cdr.TF_MESSAGE, cdr.encode(cdr.TF_MESSAGE, tf))
    assert back.transforms[0].child_frame_id == "odom"
    assert abs(cdr.quaternion_yaw(back.transforms[0].transform.rotation) - 0.5) < 1e-12


def test_rclpy_images_with_padded_rows_are_read():
    """A driver may pad rows (step > width): rclpy's bytes, read here."""
    msg = sensor.Image(height=3, width=5, encoding="mono8", step=8)
    rows = np.arange(24, dtype=np.uint8).reshape(3, 8)
    msg.data = rows.tobytes()
    got = cdr.read_image(cdr.decode(cdr.IMAGE, rclpy_ser.serialize_message(msg)))
    assert (got == rows[:, :5]).all()


def test_bad_input_is_one_message_error_naming_the_type():
    img = cdr.encode(cdr.IMAGE, cdr.image(np.zeros((4, 6), np.uint8), 1.0))
    cases = [
        (lambda: cdr.decode(cdr.IMAGE, img[:20]), "sensor_msgs/msg/Image: cannot decode 20"),
        (lambda: cdr.decode(cdr.IMAGE, b"\x00"), "shorter than the CDR header"),
        (lambda: cdr.decode(cdr.TWIST, b"\x07\x07\x00\x00" + bytes(48)), "not a CDR payload"),
        (lambda: cdr.decode("geometry_msgs/msg/Nope", img), "no such ROS 2 message type"),
        (lambda: cdr.encode(cdr.TWIST, cdr.odometry(1.0, 0, 0, 0)), "cannot encode a nav_msgs"),
        (lambda: cdr.time_msg(float("nan")), "finite"),
    ]
    deep = sensor.Image(height=2, width=2, encoding="16UC1", step=4, data=bytes(8))
    cases.append(
        (
            lambda: cdr.read_image(cdr.decode(cdr.IMAGE, rclpy_ser.serialize_message(deep))),
            "encoding '16UC1' not supported",
        )
    )
    short = cdr.image(np.zeros((4, 6), np.uint8), 1.0)
    short.height = 5
    cases.append((lambda: cdr.read_image(short), "does not fit 24 bytes"))
    junk = cdr.msg_class(cdr.COMPRESSED_IMAGE)(
        header=cdr.header(1.0), format="png", data=np.arange(9, dtype=np.uint8)
    )
    cases.append((lambda: cdr.read_compressed_image(junk), "cannot decode 9 bytes"))
    for call, words in cases:
        with pytest.raises(MessageError) as e:
            call()
        line = str(e.value)
        assert words in line and "\n" not in line, line


def test_short_names_are_taken():
    assert cdr.encode("geometry_msgs/Twist", cdr.twist(1, 2, 3)) == cdr.encode(
        cdr.TWIST, cdr.twist(1, 2, 3)
    )
