"""The catalogue of wire messages: every message class, by schema name; decoding a payload
of any of them; the payload reference of docs/protocol.md."""

from __future__ import annotations

from ..errors import MessageError
from .camera import CalibrationMsg, CompressedImageMsg, CompressedVideoMsg, ImageMsg
from .control import ControllerStateMsg
from .motion import EstopMsg, OdometryMsg, PoseMsg, TwistMsg
from .params import ParamsMsg
from .route import RouteStateMsg
from .schema import Message, decode, peek_schema, type_text
from .tracking import MatchesMsg, TeachMsg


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
    RouteStateMsg,
)
BY_SCHEMA = {m.SCHEMA: m for m in ALL_MESSAGES}


def markdown_reference() -> str:
    """The payload reference of docs/protocol.md: one section and field table per message,
    generated from the message declarations (``episervo schemas`` writes it into the doc)."""
    parts = []
    for cls in ALL_MESSAGES:
        rows = [f"| `{f.name}` | {type_text(f)} | {f.unit} | {f.doc} |" for f in cls.FIELDS]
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
