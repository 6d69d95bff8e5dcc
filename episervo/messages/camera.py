"""Camera messages: a frame (raw, PNG/JPEG-compressed, or one frame of an H.264 stream)
and the camera's calibration."""

from __future__ import annotations

import math
from typing import Annotated, ClassVar, Literal

import numpy as np

from ..errors import MessageError
from .schema import Array, Message, Seq, Stamp, meta, wire


@wire("episervo.Image", 1)
class ImageMsg(Message, frozen=True, kw_only=True):
    """A camera frame."""

    MAX_BYTES: ClassVar[int] = 64 * 1024 * 1024  # receivers narrow it to the calibrated size

    stamp: Stamp
    seq: Seq
    width: Annotated[int, meta(unit="px")]
    height: Annotated[int, meta(unit="px")]
    encoding: Annotated[Literal["mono8", "bgr8"], meta("pixel format")]
    # bytes, or a memoryview into the received payload (decoding does not copy)
    data: Annotated[bytes, meta("pixels, row-major, height x width x channels")]

    def __post_init__(self):
        ch = 1 if self.encoding == "mono8" else 3
        if self.width <= 0 or self.height <= 0 or len(self.data) != self.width * self.height * ch:
            raise ValueError(
                f"data is {len(self.data)} bytes, expected {self.width} x {self.height} x {ch}"
            )

    @classmethod
    def from_array(cls, img: np.ndarray, stamp: float, seq: int) -> "ImageMsg":
        enc = "mono8" if img.ndim == 2 else "bgr8"
        return cls(
            stamp=stamp,
            seq=seq,
            width=img.shape[1],
            height=img.shape[0],
            encoding=enc,
            data=np.ascontiguousarray(img).tobytes(),
        )

    def to_array(self) -> np.ndarray:
        a = np.frombuffer(self.data, np.uint8)
        return (
            a.reshape(self.height, self.width)
            if self.encoding == "mono8"
            else a.reshape(self.height, self.width, 3)
        )


@wire("episervo.CompressedImage", 1)
class CompressedImageMsg(Message, frozen=True, kw_only=True):
    """A camera frame compressed as PNG (lossless) or JPEG: how a recording may keep
    images (``episervo record --images``); readers give it back as an ``episervo.Image``."""

    MAX_BYTES: ClassVar[int] = 64 * 1024 * 1024

    stamp: Stamp
    seq: Seq
    width: Annotated[int, meta(unit="px")]
    height: Annotated[int, meta(unit="px")]
    encoding: Annotated[Literal["mono8", "bgr8"], meta("pixel format once decoded")]
    format: Annotated[Literal["png", "jpeg"], meta("compression")]
    data: Annotated[bytes, meta("the compressed image file")]

    @classmethod
    def from_image(cls, img: ImageMsg, fmt: str = "jpeg", quality: int = 80):
        """Compress an image (``quality``: JPEG 1-100)."""
        import cv2

        if fmt == "png":
            ok, buf = cv2.imencode(".png", img.to_array(), [cv2.IMWRITE_PNG_COMPRESSION, 1])
        elif fmt == "jpeg":
            ok, buf = cv2.imencode(".jpg", img.to_array(), [cv2.IMWRITE_JPEG_QUALITY, quality])
        else:
            raise ValueError(f"image format must be 'png' or 'jpeg', got {fmt!r}")
        if not ok:
            raise ValueError(f"OpenCV could not compress a {img.width}x{img.height} image")
        return cls(
            stamp=img.stamp,
            seq=img.seq,
            width=img.width,
            height=img.height,
            encoding=img.encoding,
            format=fmt,
            data=buf.tobytes(),
        )

    def to_image(self) -> ImageMsg:
        """The decoded frame; MessageError when the data does not decode to its size."""
        import cv2

        flag = cv2.IMREAD_GRAYSCALE if self.encoding == "mono8" else cv2.IMREAD_COLOR
        a = cv2.imdecode(np.frombuffer(self.data, np.uint8), flag)
        if a is None or a.shape[:2] != (self.height, self.width):
            raise MessageError(
                f"{self.format} data does not decode to a {self.width}x{self.height} image"
            )
        return ImageMsg.from_array(a, self.stamp, self.seq)


@wire("episervo.CompressedVideo", 1)
class CompressedVideoMsg(Message, frozen=True, kw_only=True):
    """One camera frame of an H.264 stream (Annex B, one frame per message, no B-frames, the
    SPS and PPS with every keyframe: what Foxglove's CompressedVideo takes): how a recording
    may keep a camera's images (``episervo record --images h264``). ``frame`` counts the
    frames of the stream from its first keyframe; a reader decodes from a keyframe on, and a
    frame whose predecessor is missing waits for the next keyframe. Readers give it back as
    an ``episervo.Image`` (see :mod:`episervo.video`)."""

    MAX_BYTES: ClassVar[int] = 64 * 1024 * 1024

    stamp: Stamp
    seq: Seq
    width: Annotated[int, meta(unit="px")]
    height: Annotated[int, meta(unit="px")]
    encoding: Annotated[Literal["mono8", "bgr8"], meta("pixel format once decoded")]
    format: Annotated[Literal["h264"], meta("video codec")]
    keyframe: Annotated[bool, meta("an IDR frame: decoding can start here")]
    frame: Annotated[int, meta("position in the stream, from 0")]
    data: Annotated[bytes, meta("the frame's NAL units, Annex B")]


@wire("episervo.Calibration", 2)
class CalibrationMsg(Message, frozen=True, kw_only=True):
    """The camera calibration (see docs/camera.md): a hyperbolic mirror (a, b) and a pinhole,
    or the unified model (xi) with radial-tangential distortion; the image size and the
    area that sees the scene (rim, dead zone)."""

    stamp: Stamp
    model: Annotated[Literal["hyperbolic", "unified"], meta("camera model")]
    fx: Annotated[float, meta("focal length (unified: generalised)", "px")]
    fy: Annotated[float, meta("focal length (unified: generalised)", "px")]
    cx: Annotated[float, meta(unit="px")]
    cy: Annotated[float, meta(unit="px")]
    width: Annotated[int, meta(unit="px")]
    height: Annotated[int, meta(unit="px")]
    a: Annotated[float | None, meta("hyperbolic: mirror parameter", "m")] = None
    b: Annotated[float | None, meta("hyperbolic: mirror parameter", "m")] = None
    xi: Annotated[float | None, meta("unified: mirror parameter")] = None
    skew: Annotated[float | None, meta("unified: K[0][1]; absent = 0", "px")] = None
    k1: Annotated[float | None, meta("unified: radial distortion; absent = 0")] = None
    k2: Annotated[float | None, meta("unified: radial distortion; absent = 0")] = None
    p1: Annotated[float | None, meta("unified: tangential distortion; absent = 0")] = None
    p2: Annotated[float | None, meta("unified: tangential distortion; absent = 0")] = None
    rim_px: Annotated[float | None, meta("mirror rim radius; absent = no rim", "px")] = None
    inner_px: Annotated[float | None, meta("dead zone (camera body) radius; absent = 0", "px")] = (
        None
    )
    mount_height: Annotated[float | None, meta("mirror focus above the floor", "m")] = None
    sectors_deg: Annotated[
        Array | None,
        meta("image azimuth ranges (from, to) a mast hides; absent = none", "deg", cols=2),
    ] = None

    def __post_init__(self):
        need = ("a", "b") if self.model == "hyperbolic" else ("xi",)
        missing = [n for n in need if getattr(self, n) is None]
        if missing:
            raise ValueError(f"a {self.model} calibration needs {', '.join(missing)}")
        from ..errors import CalibrationError

        try:
            self.to_camera()
        except CalibrationError as exc:
            raise ValueError(str(exc)) from None

    @classmethod
    def from_camera(cls, cam, stamp: float = 0.0, mount_height: float | None = None):
        """The message of a HyperbolicCamera or UnifiedCamera."""
        common = dict(
            fx=cam.fx,
            fy=cam.fy,
            cx=cam.cx,
            cy=cam.cy,
            width=cam.width,
            height=cam.height,
            rim_px=None if math.isinf(cam.rim_px) else cam.rim_px,
            inner_px=cam.inner_px or None,
            mount_height=mount_height,
            sectors_deg=np.array(cam.sectors_deg, np.float64).reshape(-1, 2)
            if cam.sectors_deg
            else None,
        )
        if cam.model == "hyperbolic":
            return cls(stamp=stamp, model="hyperbolic", a=cam.a, b=cam.b, **common)
        dist = {n: getattr(cam, n) or None for n in ("skew", "k1", "k2", "p1", "p2")}
        return cls(stamp=stamp, model="unified", xi=cam.xi, **dist, **common)

    def to_camera(self):
        """The camera (CalibrationError for values no camera can have)."""
        from ..camera import HyperbolicCamera, UnifiedCamera

        common = dict(
            fx=self.fx,
            fy=self.fy,
            cx=self.cx,
            cy=self.cy,
            width=self.width,
            height=self.height,
            rim_px=math.inf if self.rim_px is None else self.rim_px,
            inner_px=self.inner_px or 0.0,
            sectors_deg=()
            if self.sectors_deg is None
            else tuple((float(a), float(b)) for a, b in self.sectors_deg),
        )
        if self.model == "hyperbolic":
            return HyperbolicCamera(a=self.a, b=self.b, **common)
        return UnifiedCamera(
            xi=self.xi,
            **{n: getattr(self, n) or 0.0 for n in ("skew", "k1", "k2", "p1", "p2")},
            **common,
        )
