"""Wire messages: one typed class per message, declared once, as a msgspec Struct whose
annotations carry each field's meaning and unit; the msgpack encoding, the one decoder, the
JSON Schemas and docs/protocol.md's payload tables all come from that declaration.

Every payload is a msgpack map with ``"schema"`` (e.g. ``"episervo.Twist"``), ``"v"`` (the
schema version, an integer) and the message's fields. Arrays travel as msgpack ``bin``:
little-endian, C order, of the field's dtype, with the row count implied by the byte length
(all arrays of one message must agree). Decoding validates everything -- schema and version,
field presence and types, finite numbers where the field says so, array sizes -- and raises
:class:`~episervo.errors.MessageError` naming the field and what was wrong.
"""

from __future__ import annotations

import math
import re
import types
import typing
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal, Union

import msgspec
import numpy as np

from .errors import MessageError

_ENCODER = msgspec.msgpack.Encoder()


@dataclass(frozen=True)
class Field:
    """One message field, as derived from its declaration. kind: float | int | str | bool |
    bytes | array. unit: text for docs. finite: floats must be finite. dtype/cols: array
    element type and columns (0 = 1-D). optional: may be absent or nil. choices: allowed str
    values."""

    name: str
    kind: str
    doc: str = ""
    unit: str = ""
    finite: bool = True
    dtype: str = "float64"
    cols: int = 0
    optional: bool = False
    choices: tuple[str, ...] = ()


def meta(
    doc: str = "", unit: str = "", *, finite: bool = True, dtype: str = "float64", cols: int = 0
) -> msgspec.Meta:
    """The annotation of a field: ``Annotated[float, meta("forward", "m/s")]``."""
    extra: dict[str, Any] = {"unit": unit, "finite": finite}
    if dtype != "float64" or cols:
        extra.update(dtype=dtype, cols=cols)
    return msgspec.Meta(description=doc, extra=extra)


#: an array field's declared type (on the wire: ``bin``)
Array = np.ndarray

_KINDS = {float: "float", int: "int", str: "str", bool: "bool", bytes: "bytes", np.ndarray: "array"}


def _field_of(name: str, hint) -> Field:
    """Field record from an annotation: ``Annotated[T | None, Meta]`` / ``Literal[...]``."""
    doc, extra = "", {}
    if typing.get_origin(hint) is Annotated:
        hint, *metas = typing.get_args(hint)
        for m in metas:
            if isinstance(m, msgspec.Meta):
                doc, extra = m.description or "", dict(m.extra or {})
    optional = False
    if typing.get_origin(hint) in (Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        optional = len(args) < len(typing.get_args(hint))
        hint = args[0]
    choices: tuple[str, ...] = ()
    if typing.get_origin(hint) is Literal:
        choices, hint = tuple(typing.get_args(hint)), str
    kind = _KINDS[hint]
    return Field(
        name,
        kind,
        doc,
        extra.get("unit", ""),
        extra.get("finite", True),
        extra.get("dtype", "float64"),
        extra.get("cols", 0),
        optional,
        choices,
    )


class Message(msgspec.Struct, frozen=True):
    """Base of wire messages. A subclass is declared with :func:`wire` (schema and version),
    its fields in wire order, each annotated with :func:`meta`; its docstring is the
    message's description."""

    SCHEMA: ClassVar[str]
    NAME: ClassVar[str]  # the schema without its namespace: "Twist"
    VERSION: ClassVar[int]
    FIELDS: ClassVar[tuple[Field, ...]]
    DOC: ClassVar[str] = ""
    #: a receiver rejects larger payloads before decoding them (per key it may set less)
    MAX_BYTES: ClassVar[int] = 64 * 1024
    _PLAN: ClassVar[tuple]
    _WIRE: ClassVar[Any]

    def encode(self) -> bytes:
        """The msgpack payload (arrays are written from their buffers, not copied first)."""
        d: dict[str, Any] = {"schema": self.SCHEMA, "v": self.VERSION}
        for f, kind, dt, _ in self._PLAN:
            v = getattr(self, f.name)
            if v is None:
                continue
            if kind == "array":
                v = memoryview(np.ascontiguousarray(v, dtype=dt))
            elif kind == "float":
                v = float(v)
            elif kind == "int":
                v = int(v)
            d[f.name] = v
        return _ENCODER.encode(d)

    @classmethod
    def decode(cls, payload: bytes):
        return decode(payload, cls)

    @classmethod
    def json_schema(cls) -> dict:
        props: dict[str, Any] = {"schema": {"const": cls.SCHEMA}, "v": {"const": cls.VERSION}}
        required = ["schema", "v"]
        for f in cls.FIELDS:
            if f.kind == "array":
                p = {
                    "type": "string",
                    "contentEncoding": "base64",
                    "description": f"{f.doc} ({f.dtype} little-endian, C order"
                    + (f", {f.cols} columns" if f.cols else "")
                    + ")",
                }
            else:
                p = {
                    "type": {
                        "float": "number",
                        "int": "integer",
                        "str": "string",
                        "bool": "boolean",
                        "bytes": "string",
                    }[f.kind]
                }
                if f.kind == "bytes":
                    p["contentEncoding"] = "base64"
                if f.choices:
                    p["enum"] = list(f.choices)
                p["description"] = f.doc + (f" [{f.unit}]" if f.unit else "")
            props[f.name] = p
            if not f.optional:
                required.append(f.name)
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": cls.SCHEMA,
            "description": cls.DOC,
            "type": "object",
            "properties": props,
            "required": required,
        }


class _Header(msgspec.Struct, kw_only=True):
    schema: Any = None
    v: Any = None
    stamp: Any = None
    seq: Any = None


_PEEK = msgspec.msgpack.Decoder(_Header)


def _as_bytes(payload) -> bytes:
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise MessageError(f"payload must be bytes, got {type(payload).__name__}")
    return payload


#: what msgspec raises beyond its own errors on hostile input: RecursionError for maps or
#: arrays nested deeper than the interpreter's recursion limit (about 1000 levels; a
#: message is one map deep), MemoryError for a length it cannot allocate. Both mean "not a
#: message": every decoder here turns them into MessageError, so a receiver counts them.
_HOSTILE = (RecursionError, MemoryError)


def _hostile_reason(exc: BaseException) -> str:
    if isinstance(exc, RecursionError):
        return "not a message: msgpack nested too deep"
    return "not a message: msgpack too large to decode"


def peek_header(payload: bytes) -> tuple[str, int, float | None]:
    """(schema, version, stamp or None) of a payload, without validating the other fields."""
    try:
        h = _PEEK.decode(_as_bytes(payload))
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise MessageError(_reason(exc)) from None
    except _HOSTILE as exc:
        raise MessageError(_hostile_reason(exc)) from None
    s, v, t = h.schema, h.v, h.stamp
    if not isinstance(s, str) or not isinstance(v, int) or isinstance(v, bool):
        raise MessageError("missing 'schema' (str) or 'v' (int)")
    ok = isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
    return s, v, float(t) if ok else None


def peek_seq(payload: bytes) -> int | None:
    """The payload's ``seq`` (an int >= 0), or None when it has none (or is not msgpack)."""
    try:
        q = _PEEK.decode(_as_bytes(payload)).seq
    except (msgspec.DecodeError, msgspec.ValidationError, MessageError, *_HOSTILE):
        return None
    return q if isinstance(q, int) and not isinstance(q, bool) and q >= 0 else None


def peek_schema(payload: bytes) -> tuple[str, int]:
    """(schema, version) of a payload, without validating the fields."""
    return peek_header(payload)[:2]


_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$\.(?P<field>\w+)`.*)?$", re.S)


def _reason(exc: Exception) -> str:
    """msgspec's error in this module's words, naming the field."""
    text = str(exc)
    if isinstance(exc, msgspec.DecodeError) and not isinstance(exc, msgspec.ValidationError):
        return f"not msgpack: {text}"
    m = re.match(r"Object missing required field `(\w+)`", text)
    if m:
        return f"missing field {m.group(1)!r}"
    m = _AT.match(text)
    what, field = m.group("what"), m.group("field")
    what = re.sub(
        r"Expected `(\w+)`, got `(\w+)`", lambda g: f"expected {g.group(1)}, got {g.group(2)}", what
    )
    if what.startswith("expected object"):
        return "expected a msgpack map" + what[len("expected object") :]
    return f"{field}: {what}" if field else what


def decode(payload: bytes, cls: type[Message]):
    """Decode and validate ``payload`` as ``cls``; raises MessageError naming the field.

    msgspec parses and type-checks against the message's declaration in one pass, leaving
    ``bin`` values as views into ``payload`` (an image is not copied); the remaining checks
    (schema and version, finite numbers, array sizes) follow."""
    try:
        w = cls._WIRE.decode(_as_bytes(payload))
    except _HOSTILE as exc:
        raise MessageError(_hostile_reason(exc), cls.SCHEMA) from None
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        try:  # a wrong schema or version says so first, whatever the fields
            s, v = peek_schema(payload)
        except MessageError:
            raise MessageError(_reason(exc), cls.SCHEMA) from None
        _check_header(cls, s, v)
        raise MessageError(_reason(exc), cls.SCHEMA) from None
    _check_header(cls, w.schema, w.v)
    return _build(cls, w)


def _check_header(cls: type[Message], s, v) -> None:
    if s != cls.SCHEMA:
        raise MessageError(f"schema is {s!r}, expected {cls.SCHEMA!r}", cls.SCHEMA)
    if v != cls.VERSION:
        raise MessageError(
            f"version {v!r} not supported (this build speaks v{cls.VERSION})", cls.SCHEMA
        )


def _build(cls: type[Message], w):
    """Check the decoded values of ``w`` and make the message."""
    kw: dict[str, Any] = {}
    rows = None
    for f, kind, dt, width in cls._PLAN:
        x = getattr(w, f.name)
        if x is None:
            if f.optional:
                kw[f.name] = None
                continue
            raise MessageError(f"missing field {f.name!r}", cls.SCHEMA)
        if kind == "array":
            if len(x) % width:
                raise MessageError(
                    f"{f.name}: {len(x)} bytes is not a whole number of {width}-byte rows",
                    cls.SCHEMA,
                )
            # a read-only view on the payload's bytes when the wire order is native
            a = np.frombuffer(x, dtype=dt)
            if f.cols:
                a = a.reshape(-1, f.cols)
            if rows is not None and a.shape[0] != rows:
                raise MessageError(
                    f"{f.name}: {a.shape[0]} rows, other arrays have {rows}", cls.SCHEMA
                )
            rows = a.shape[0]
            if f.finite and dt.kind == "f" and not np.isfinite(a).all():
                raise MessageError(f"{f.name}: NaN or inf", cls.SCHEMA)
            kw[f.name] = a if dt.isnative else a.astype(dt.newbyteorder("="))
            continue
        if kind == "float":
            x = float(x)
            if f.finite and not math.isfinite(x):
                raise MessageError(f"{f.name}: not finite ({x})", cls.SCHEMA)
        kw[f.name] = x
    try:
        return cls(**kw)
    except (TypeError, ValueError) as exc:
        raise MessageError(str(exc), cls.SCHEMA) from None


_WIRE_TYPES = {
    "float": float,
    "int": int,
    "str": str,
    "bool": bool,
    "bytes": memoryview,
    "array": memoryview,
}


def _wire_decoder(c: type[Message]) -> msgspec.msgpack.Decoder:
    """A msgspec decoder for the payload map of ``c``: schema, v and the fields, with their
    wire types (bin as memoryview: no copy); unknown keys are ignored."""
    fields: list[tuple] = [("schema", object), ("v", object)]
    for f in c.FIELDS:
        t: Any = _WIRE_TYPES[f.kind]
        if f.choices:
            t = Literal[f.choices]
        fields.append((f.name, t | None, None) if f.optional else (f.name, t))
    return msgspec.msgpack.Decoder(msgspec.defstruct(c.__name__ + "Wire", fields, kw_only=True))


def wire(schema: str, version: int):
    """Class decorator of a message: its schema name and version; the fields, their kinds,
    units and meanings are read from the class's own annotations."""

    def wrap(c):
        c.SCHEMA, c.VERSION = schema, version
        c.NAME = schema.rsplit(".", 1)[-1]
        c.DOC = " ".join((c.__doc__ or "").split())
        hints = typing.get_type_hints(c, include_extras=True)
        c.FIELDS = tuple(_field_of(n, hints[n]) for n in c.__struct_fields__)
        plan = []
        for f in c.FIELDS:  # worked out once: (field, kind, wire dtype, row bytes)
            dt = np.dtype(f.dtype).newbyteorder("<") if f.kind == "array" else None
            plan.append((f, f.kind, dt, dt.itemsize * max(f.cols, 1) if dt else 0))
        c._PLAN = tuple(plan)
        c._WIRE = _wire_decoder(c)
        return c

    return wrap


Stamp = Annotated[
    float, meta("time of the data (sender's clock, or simulated time in lockstep)", "s")
]
Seq = Annotated[int, meta("sequence number of the frame this message belongs to")]
ComputeMs = Annotated[
    float | None,
    meta(
        "time the sender's algorithm step took on this frame (wall clock; excludes decoding, "
        "queueing and publishing)",
        "ms",
    ),
]


@wire("episervo.Image", 1)
class ImageMsg(Message, frozen=True):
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
        return cls(stamp, seq, img.shape[1], img.shape[0], enc, np.ascontiguousarray(img).tobytes())

    def to_array(self) -> np.ndarray:
        a = np.frombuffer(self.data, np.uint8)
        return (
            a.reshape(self.height, self.width)
            if self.encoding == "mono8"
            else a.reshape(self.height, self.width, 3)
        )


@wire("episervo.CompressedImage", 1)
class CompressedImageMsg(Message, frozen=True):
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
        return cls(img.stamp, img.seq, img.width, img.height, img.encoding, fmt, buf.tobytes())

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
class CompressedVideoMsg(Message, frozen=True):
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
class CalibrationMsg(Message, frozen=True):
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
        from .errors import CalibrationError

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
            return cls(stamp, "hyperbolic", a=cam.a, b=cam.b, **common)
        dist = {n: getattr(cam, n) or None for n in ("skew", "k1", "k2", "p1", "p2")}
        return cls(stamp, "unified", xi=cam.xi, **dist, **common)

    def to_camera(self):
        """The camera (CalibrationError for values no camera can have)."""
        from .camera import HyperbolicCamera, UnifiedCamera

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


@wire("episervo.Matches", 1)
class MatchesMsg(Message, frozen=True):
    """Matched feature pairs of one frame, desired <-> current."""

    MAX_PAIRS: ClassVar[int] = 20_000
    MAX_BYTES: ClassVar[int] = MAX_PAIRS * (8 + 16 + 16 + 4) + 4096

    stamp: Stamp
    seq: Seq
    status: Annotated[Literal["OK", "DEGRADED", "LOST"], meta("tracker state")]
    reason: str
    ids: Annotated[Array, meta("track ids", dtype="int64")]
    desired_px: Annotated[Array, meta("desired-image pixels (u, v)", "px", cols=2)]
    current_px: Annotated[Array, meta("current-image pixels (u, v)", "px", cols=2)]
    quality: Annotated[Array, meta("per pair, (0, 1]", dtype="float32")]
    compute_ms: ComputeMs = None

    @classmethod
    def empty(cls, stamp: float, seq: int, status: str, reason: str) -> "MatchesMsg":
        """No pairs, with a status and its reason (e.g. LOST: no camera image)."""
        e = np.zeros((0, 2))
        return cls(stamp, seq, status, reason, np.zeros(0, np.int64), e, e, np.zeros(0, np.float32))


@wire("episervo.Twist", 1)
class TwistMsg(Message, frozen=True):
    """Velocity command in the robot frame."""

    stamp: Stamp
    seq: Seq
    vx: Annotated[float, meta("forward", "m/s")]
    vy: Annotated[float, meta("left", "m/s")]
    omega: Annotated[float, meta("counter-clockwise about +z", "rad/s")]


@wire("episervo.Odometry", 1)
class OdometryMsg(Message, frozen=True):
    """The base's integrated pose and velocity (odometry frame)."""

    stamp: Stamp
    seq: Seq
    x: Annotated[float, meta(unit="m")]
    y: Annotated[float, meta(unit="m")]
    theta: Annotated[float, meta(unit="rad")]
    vx: Annotated[float, meta(unit="m/s")]
    vy: Annotated[float, meta(unit="m/s")]
    omega: Annotated[float, meta(unit="rad/s")]
    estop: Annotated[bool, meta("e-stop latched")]
    timed_out: Annotated[bool, meta("no command within the command timeout")]
    estop_reason: Annotated[
        str | None,
        meta(
            "why the e-stop is latched (absent when released), e.g. "
            "'e-stop state cannot be saved: ...'"
        ),
    ] = None


@wire("episervo.Pose", 1)
class PoseMsg(Message, frozen=True):
    """Ground-truth robot pose in the world frame (simulation)."""

    stamp: Stamp
    seq: Seq
    x: Annotated[float, meta(unit="m")]
    y: Annotated[float, meta(unit="m")]
    theta: Annotated[float, meta(unit="rad")]


@wire("episervo.Estop", 1)
class EstopMsg(Message, frozen=True):
    """Engage (latched) or release the base's emergency stop."""

    stamp: Stamp
    engage: Annotated[bool, meta("true: stop and latch; false: release")]
    reason: str | None = None


@wire("episervo.ControllerState", 2)
class ControllerStateMsg(Message, frozen=True):
    """The controller's phase and measures, per frame. v2: the terminal phase STALLED
    (stopped before the image could confirm arrival) and the arrival estimate
    (distance_estimate, noise_px)."""

    stamp: Stamp
    seq: Seq
    phase: Literal["ALIGN", "ROTATE", "DISAMBIGUATE", "TRANSLATE", "DONE", "STALLED", "FAILED"]
    reason: str
    xi: Annotated[float, meta("auto-epipolar measure", finite=False)]
    s: Annotated[float, meta("summed bi-conic arc lengths", "px", finite=False)]
    n_pairs: int
    vx: Annotated[float, meta(unit="m/s")]
    vy: Annotated[float, meta(unit="m/s")]
    omega: Annotated[float, meta(unit="rad/s")]
    heading_estimate: Annotated[float | None, meta(unit="rad", finite=False)] = None
    compute_ms: ComputeMs = None
    distance_estimate: Annotated[
        float | None,
        meta(
            "the controller's estimate of the distance to the goal, from the image (TRANSLATE on)",
            "m",
            finite=False,
        ),
    ] = None
    noise_px: Annotated[
        float | None, meta("its estimate of the per-pair measurement noise", "px", finite=False)
    ] = None


@wire("episervo.Teach", 1)
class TeachMsg(Message, frozen=True):
    """Make the next camera image the tracker's desired image."""

    stamp: Stamp


@wire("episervo.Params", 1)
class ParamsMsg(Message, frozen=True):
    """A node's parameters (docs/parameters.md): its answer on ``<node>/params``, also
    published there at its start and after each change, so a recording holds them. As the
    payload of a query on ``<node>/params/set``: the changes asked for (values typed, or as
    text); the answer then says whether they were taken, or why not."""

    stamp: Stamp
    node: Annotated[str, meta("the node's name")]
    values: Annotated[
        str, meta("JSON object: every parameter by key, with its value (a set: the changes)")
    ]
    live: Annotated[str | None, meta("JSON list: the keys that may change while the node runs")] = (
        None
    )
    ok: Annotated[bool | None, meta("the answer to a set: the changes were taken")] = None
    reason: Annotated[str | None, meta("the answer to a set: why they were not")] = None
    last_frame: Annotated[
        int | None,
        meta(
            "the answer to a set: the newest frame (seq) the node had processed when the "
            "changes took effect; the frames after it run with them"
        ),
    ] = None


ALL_MESSAGES: tuple[type[Message], ...] = (
    ImageMsg,
    CompressedImageMsg,
    CompressedVideoMsg,
    CalibrationMsg,
    MatchesMsg,
    TwistMsg,
    OdometryMsg,
    PoseMsg,
    EstopMsg,
    ControllerStateMsg,
    TeachMsg,
    ParamsMsg,
)
BY_SCHEMA = {m.SCHEMA: m for m in ALL_MESSAGES}


def _type_text(f: Field) -> str:
    if f.kind == "array":
        t = f"bin: {f.dtype}" + (f" x {f.cols}" if f.cols else "")
    else:
        t = f.kind + (f" ({' / '.join(f.choices)})" if f.choices else "")
    if f.optional:
        t += ", optional"
    if f.kind in ("float", "array") and not f.finite:
        t += ", may be NaN"
    return t


def markdown_reference() -> str:
    """The payload reference of docs/protocol.md: one section and field table per message,
    generated from the definitions above (``episervo schemas`` writes it into the doc)."""
    parts = []
    for cls in ALL_MESSAGES:
        rows = [f"| `{f.name}` | {_type_text(f)} | {f.unit} | {f.doc} |" for f in cls.FIELDS]
        parts.append(
            f"### `{cls.SCHEMA}` v{cls.VERSION}\n\n{cls.DOC}\n\n"
            "| field | type | unit | meaning |\n|---|---|---|---|\n" + "\n".join(rows) + "\n"
        )
    return "\n".join(parts)


def decode_any(payload: bytes) -> Message:
    """Decode a payload of any known schema; MessageError for an unknown one."""
    s, _ = peek_schema(payload)
    cls = BY_SCHEMA.get(s)
    if cls is None:
        raise MessageError(f"unknown schema {s!r}; known: {sorted(BY_SCHEMA)}")
    return decode(payload, cls)
