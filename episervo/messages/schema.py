"""The framework of the wire messages: a message is declared once, as a msgspec Struct
whose annotations (:func:`meta`) carry each field's meaning and unit, and :func:`wire` gives it
its schema name and version; the msgpack encoding, the one decoder, the JSON Schemas and
docs/protocol.md's payload tables all come from that declaration.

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

from ..errors import MessageError

_ENCODER = msgspec.msgpack.Encoder()


@dataclass(frozen=True, kw_only=True)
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
        name=name,
        kind=kind,
        doc=doc,
        unit=extra.get("unit", ""),
        finite=extra.get("finite", True),
        dtype=extra.get("dtype", "float64"),
        cols=extra.get("cols", 0),
        optional=optional,
        choices=choices,
    )


class Message(msgspec.Struct, frozen=True):
    """Base of wire messages. A subclass is declared with :func:`wire` (schema and version),
    its fields in wire order, each annotated with :func:`meta`; its docstring is the
    message's description. A message of more than five fields is declared ``kw_only=True``
    and built by keyword (the wire is a map by name, so this changes no byte)."""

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


#: the fields most messages share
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


def type_text(f: Field) -> str:
    """A field's type as docs/protocol.md's tables give it: ``float, optional``,
    ``bin: float64 x 2``, ``str (OK / LOST)``."""
    if f.kind == "array":
        t = f"bin: {f.dtype}" + (f" x {f.cols}" if f.cols else "")
    else:
        t = f.kind + (f" ({' / '.join(f.choices)})" if f.choices else "")
    if f.optional:
        t += ", optional"
    if f.kind in ("float", "array") and not f.finite:
        t += ", may be NaN"
    return t
