"""Wire messages: one typed class per message, declared once (see :mod:`.schema`, the
framework: declaration, msgpack encoding, the one decoder, JSON Schemas), grouped by topic in
the catalogue (:mod:`.camera`, :mod:`.tracking`, :mod:`.motion`, :mod:`.control`,
:mod:`.params`, :mod:`.route`; every message by schema name in :mod:`.catalogue`)."""

from ..errors import MessageError
from .camera import CalibrationMsg, CompressedImageMsg, CompressedVideoMsg, ImageMsg
from .catalogue import ALL_MESSAGES, BY_SCHEMA, decode_any, markdown_reference
from .control import ControllerStateMsg
from .motion import EstopMsg, OdometryMsg, PoseMsg, TwistMsg
from .params import ParamsMsg
from .route import RouteStateMsg
from .schema import (
    Array,
    ComputeMs,
    Field,
    Message,
    Seq,
    Stamp,
    decode,
    meta,
    peek_header,
    peek_schema,
    peek_seq,
    wire,
)
from .tracking import MatchesMsg, TeachMsg

__all__ = [
    "ALL_MESSAGES",
    "BY_SCHEMA",
    "Array",
    "CalibrationMsg",
    "CompressedImageMsg",
    "CompressedVideoMsg",
    "ComputeMs",
    "ControllerStateMsg",
    "EstopMsg",
    "Field",
    "ImageMsg",
    "MatchesMsg",
    "Message",
    "MessageError",
    "OdometryMsg",
    "ParamsMsg",
    "PoseMsg",
    "RouteStateMsg",
    "Seq",
    "Stamp",
    "TeachMsg",
    "TwistMsg",
    "decode",
    "decode_any",
    "markdown_reference",
    "meta",
    "peek_header",
    "peek_schema",
    "peek_seq",
    "wire",
]
