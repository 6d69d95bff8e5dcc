"""Wire messages: one typed class per message, msgpack encoding, JSON Schema from the same
definitions. The protocol is documented in ``docs/protocol.md``.

Every payload is a msgpack map with ``"schema"`` (e.g. ``"episervo.Twist"``), ``"v"`` (the
schema version, an integer) and the message's fields. Arrays travel as msgpack ``bin``:
little-endian, C order, of the field's dtype, with the row count implied by the byte length
(all arrays of one message must agree). Decoding validates everything -- schema and version,
field presence and types, finite numbers where the field says so, array sizes -- and raises
:class:`~episervo.errors.MessageError` naming what was wrong.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import msgpack
import msgspec
import numpy as np

from .errors import MessageError

_ENCODER = msgspec.msgpack.Encoder()
_PY_TYPES = {
    "float": (int, float),
    "int": (int,),
    "str": (str,),
    "bool": (bool,),
    "bytes": (bytes,),
}


@dataclass(frozen=True)
class Field:
    """One message field. kind: float | int | str | bool | bytes | array. unit: text for docs.
    finite: floats must be finite. dtype/cols: array element type and columns (0 = 1-D).
    optional: may be absent or nil. choices: allowed str values."""

    name: str
    kind: str
    doc: str = ""
    unit: str = ""
    finite: bool = True
    dtype: str = "float64"
    cols: int = 0
    optional: bool = False
    choices: tuple[str, ...] = ()


class Message:
    """Base of wire messages: subclasses are frozen dataclasses with SCHEMA, VERSION, FIELDS."""

    SCHEMA: ClassVar[str]
    NAME: ClassVar[str]  # the schema without its namespace: "Twist"
    VERSION: ClassVar[int]
    FIELDS: ClassVar[tuple[Field, ...]]
    DOC: ClassVar[str] = ""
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


def _unpack(payload: bytes) -> dict:
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise MessageError(f"payload must be bytes, got {type(payload).__name__}")
    try:
        d = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types
        raise MessageError(f"not msgpack: {type(exc).__name__}: {exc}") from None
    if not isinstance(d, dict):
        raise MessageError(f"expected a msgpack map, got {type(d).__name__}")
    return d


def peek_header(payload: bytes) -> tuple[str, int, float | None]:
    """(schema, version, stamp or None) of a payload, without validating the other fields."""
    d = _unpack(payload)
    s, v, t = d.get("schema"), d.get("v"), d.get("stamp")
    if not isinstance(s, str) or not isinstance(v, int):
        raise MessageError("missing 'schema' (str) or 'v' (int)")
    ok = isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
    return s, v, float(t) if ok else None


def peek_schema(payload: bytes) -> tuple[str, int]:
    """(schema, version) of a payload, without validating the fields."""
    return peek_header(payload)[:2]


def decode(payload: bytes, cls: type[Message]):
    """Decode and validate ``payload`` as ``cls``; raises MessageError.

    msgspec parses and type-checks against the message's fields in one pass, leaving ``bin``
    values as views into ``payload`` (an image is not copied); the remaining checks (finite
    numbers, array sizes) follow. A payload msgspec rejects is examined again field by field,
    so the error names the field and the reason in this module's words."""
    try:
        w = cls._WIRE.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError, TypeError) as exc:
        _decode_checked(payload, cls)  # raises with a precise reason
        raise MessageError(str(exc), cls.SCHEMA) from None
    _check_header(cls, w.schema, w.v)
    return _build(cls, msgspec.structs.asdict(w), typed=True)


def _decode_checked(payload: bytes, cls: type[Message]):
    """The field-by-field decoder (plain msgpack, every type checked here)."""
    d = _unpack(payload)
    _check_header(cls, d.get("schema"), d.get("v"))
    return _build(cls, d, typed=False)


def _check_header(cls: type[Message], s, v) -> None:
    if s != cls.SCHEMA:
        raise MessageError(f"schema is {s!r}, expected {cls.SCHEMA!r}", cls.SCHEMA)
    if v != cls.VERSION:
        raise MessageError(
            f"version {v!r} not supported (this build speaks v{cls.VERSION})", cls.SCHEMA
        )


def _build(cls: type[Message], d: dict, typed: bool):
    """Check the values of ``d`` (types too unless ``typed``) and make the message."""
    kw: dict[str, Any] = {}
    rows = None
    for f, kind, dt, width in cls._PLAN:
        x = d.get(f.name)
        if x is None:
            if f.optional:
                kw[f.name] = None
                continue
            raise MessageError(f"missing field {f.name!r}", cls.SCHEMA)
        if kind == "array":
            if not typed and type(x) is not bytes:
                raise MessageError(f"{f.name}: expected bin, got {type(x).__name__}", cls.SCHEMA)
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
        if not typed:
            ok = isinstance(x, _PY_TYPES[kind]) and not (
                kind in ("int", "float") and isinstance(x, bool)
            )
            if not ok:
                raise MessageError(f"{f.name}: expected {kind}, got {type(x).__name__}", cls.SCHEMA)
        if kind == "float":
            x = float(x)
            if f.finite and not math.isfinite(x):
                raise MessageError(f"{f.name}: not finite ({x})", cls.SCHEMA)
        if f.choices and x not in f.choices:
            raise MessageError(f"{f.name}: {x!r} not one of {list(f.choices)}", cls.SCHEMA)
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
    fields = [("schema", object), ("v", object)]
    for f in c.FIELDS:
        t = _WIRE_TYPES[f.kind]
        if f.choices:
            t = Literal[f.choices]
        fields.append((f.name, t | None, None) if f.optional else (f.name, t))
    return msgspec.msgpack.Decoder(msgspec.defstruct(c.__name__ + "Wire", fields, kw_only=True))


def _message(schema: str, version: int, doc: str, *fields: Field):
    """Class decorator: attach the wire definition to a frozen dataclass."""

    def wrap(c):
        c.SCHEMA, c.VERSION, c.DOC, c.FIELDS = schema, version, doc, fields
        c.NAME = schema.rsplit(".", 1)[-1]
        names = [f.name for f in dataclasses.fields(c)]
        if names != [f.name for f in fields]:
            raise TypeError(f"{c.__name__}: dataclass fields {names} != wire fields")
        # per field, worked out once: (field, kind, wire dtype (little-endian), row bytes)
        plan = []
        for f in fields:
            dt = np.dtype(f.dtype).newbyteorder("<") if f.kind == "array" else None
            plan.append((f, f.kind, dt, dt.itemsize * max(f.cols, 1) if dt else 0))
        c._PLAN = tuple(plan)
        c._WIRE = _wire_decoder(c)
        return c

    return wrap


STAMP = Field(
    "stamp", "float", "time of the data (sender's clock, or simulated time in lockstep)", "s"
)
SEQ = Field("seq", "int", "sequence number of the frame this message belongs to")
COMPUTE_MS = Field(
    "compute_ms",
    "float",
    "time the sender's algorithm step took on this frame "
    "(wall clock; excludes decoding, queueing and publishing)",
    "ms",
    optional=True,
)


@_message(
    "episervo.Image",
    1,
    "A camera frame.",
    STAMP,
    SEQ,
    Field("width", "int", unit="px"),
    Field("height", "int", unit="px"),
    Field("encoding", "str", "pixel format", choices=("mono8", "bgr8")),
    Field("data", "bytes", "pixels, row-major, height x width x channels"),
)
@dataclass(frozen=True)
class ImageMsg(Message):
    stamp: float
    seq: int
    width: int
    height: int
    encoding: str
    data: bytes  # or a memoryview into the received payload (decoding does not copy)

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


@_message(
    "episervo.Calibration",
    1,
    "The camera calibration (see docs/camera.md).",
    STAMP,
    Field("a", "float", unit="m"),
    Field("b", "float", unit="m"),
    Field("fx", "float", unit="px"),
    Field("fy", "float", unit="px"),
    Field("cx", "float", unit="px"),
    Field("cy", "float", unit="px"),
    Field("width", "int", unit="px"),
    Field("height", "int", unit="px"),
    Field("rim_px", "float", "mirror rim radius; absent = no rim", "px", optional=True),
    Field("mount_height", "float", "mirror focus above the floor", "m", optional=True),
)
@dataclass(frozen=True)
class CalibrationMsg(Message):
    stamp: float
    a: float
    b: float
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    rim_px: float | None = None
    mount_height: float | None = None

    @classmethod
    def from_camera(cls, cam, stamp: float = 0.0, mount_height: float | None = None):
        return cls(
            stamp,
            cam.a,
            cam.b,
            cam.fx,
            cam.fy,
            cam.cx,
            cam.cy,
            cam.width,
            cam.height,
            None if math.isinf(cam.rim_px) else cam.rim_px,
            mount_height,
        )

    def to_camera(self):
        from .camera import HyperbolicCamera

        return HyperbolicCamera(
            self.a,
            self.b,
            self.fx,
            self.fy,
            self.cx,
            self.cy,
            self.width,
            self.height,
            math.inf if self.rim_px is None else self.rim_px,
        )


@_message(
    "episervo.Matches",
    1,
    "Matched feature pairs of one frame, desired <-> current.",
    STAMP,
    SEQ,
    Field("status", "str", "tracker state", choices=("OK", "DEGRADED", "LOST")),
    Field("reason", "str"),
    Field("ids", "array", "track ids", dtype="int64"),
    Field("desired_px", "array", "desired-image pixels (u, v)", "px", cols=2),
    Field("current_px", "array", "current-image pixels (u, v)", "px", cols=2),
    Field("quality", "array", "per pair, (0, 1]", dtype="float32"),
    COMPUTE_MS,
)
@dataclass(frozen=True)
class MatchesMsg(Message):
    stamp: float
    seq: int
    status: str
    reason: str
    ids: np.ndarray
    desired_px: np.ndarray
    current_px: np.ndarray
    quality: np.ndarray
    compute_ms: float | None = None


@_message(
    "episervo.Twist",
    1,
    "Velocity command in the robot frame.",
    STAMP,
    SEQ,
    Field("vx", "float", "forward", "m/s"),
    Field("vy", "float", "left", "m/s"),
    Field("omega", "float", "counter-clockwise about +z", "rad/s"),
)
@dataclass(frozen=True)
class TwistMsg(Message):
    stamp: float
    seq: int
    vx: float
    vy: float
    omega: float


@_message(
    "episervo.Odometry",
    1,
    "The base's integrated pose and velocity (odometry frame).",
    STAMP,
    SEQ,
    Field("x", "float", unit="m"),
    Field("y", "float", unit="m"),
    Field("theta", "float", unit="rad"),
    Field("vx", "float", unit="m/s"),
    Field("vy", "float", unit="m/s"),
    Field("omega", "float", unit="rad/s"),
    Field("estop", "bool", "e-stop latched"),
    Field("timed_out", "bool", "no command within the command timeout"),
)
@dataclass(frozen=True)
class OdometryMsg(Message):
    stamp: float
    seq: int
    x: float
    y: float
    theta: float
    vx: float
    vy: float
    omega: float
    estop: bool
    timed_out: bool


@_message(
    "episervo.Pose",
    1,
    "Ground-truth robot pose in the world frame (simulation).",
    STAMP,
    SEQ,
    Field("x", "float", unit="m"),
    Field("y", "float", unit="m"),
    Field("theta", "float", unit="rad"),
)
@dataclass(frozen=True)
class PoseMsg(Message):
    stamp: float
    seq: int
    x: float
    y: float
    theta: float


@_message(
    "episervo.Estop",
    1,
    "Engage (latched) or release the base's emergency stop.",
    STAMP,
    Field("engage", "bool", "true: stop and latch; false: release"),
    Field("reason", "str", optional=True),
)
@dataclass(frozen=True)
class EstopMsg(Message):
    stamp: float
    engage: bool
    reason: str | None = None


@_message(
    "episervo.ControllerState",
    2,
    "The controller's phase and measures, per frame. v2: "
    "the terminal phase STALLED (stopped before the image could confirm arrival) and the "
    "arrival estimate (distance_estimate, noise_px).",
    STAMP,
    SEQ,
    Field(
        "phase",
        "str",
        choices=("ALIGN", "ROTATE", "DISAMBIGUATE", "TRANSLATE", "DONE", "STALLED", "FAILED"),
    ),
    Field("reason", "str"),
    Field("xi", "float", "auto-epipolar measure", finite=False),
    Field("s", "float", "summed bi-conic arc lengths", "px", finite=False),
    Field("n_pairs", "int"),
    Field("vx", "float", unit="m/s"),
    Field("vy", "float", unit="m/s"),
    Field("omega", "float", unit="rad/s"),
    Field("heading_estimate", "float", unit="rad", finite=False, optional=True),
    COMPUTE_MS,
    Field(
        "distance_estimate",
        "float",
        "the controller's estimate of the distance to the goal, from the image (TRANSLATE on)",
        "m",
        finite=False,
        optional=True,
    ),
    Field(
        "noise_px",
        "float",
        "its estimate of the per-pair measurement noise",
        "px",
        finite=False,
        optional=True,
    ),
)
@dataclass(frozen=True)
class ControllerStateMsg(Message):
    stamp: float
    seq: int
    phase: str
    reason: str
    xi: float
    s: float
    n_pairs: int
    vx: float
    vy: float
    omega: float
    heading_estimate: float | None = None
    compute_ms: float | None = None
    distance_estimate: float | None = None
    noise_px: float | None = None


@_message("episervo.Teach", 1, "Make the next camera image the tracker's desired image.", STAMP)
@dataclass(frozen=True)
class TeachMsg(Message):
    stamp: float


ALL_MESSAGES: tuple[type[Message], ...] = (
    ImageMsg,
    CalibrationMsg,
    MatchesMsg,
    TwistMsg,
    OdometryMsg,
    PoseMsg,
    EstopMsg,
    ControllerStateMsg,
    TeachMsg,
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
