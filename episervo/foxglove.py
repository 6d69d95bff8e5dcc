"""``episervo export foxglove``: a recording rewritten with JSON channels Foxglove opens.

Foxglove does not decode msgpack; it reads JSON with a JSON Schema. Images become
``foxglove.RawImage`` (data base64); every other message becomes a JSON object of its fields
(arrays as lists of numbers), so poses, commands and the controller state plot directly.
"""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from .messages import BY_SCHEMA, ImageMsg, MessageError, decode
from .recording import ReadResult, iter_recording

RAW_IMAGE_SCHEMA = {
    "title": "foxglove.RawImage",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "frame_id": {"type": "string"},
        "width": {"type": "integer"},
        "height": {"type": "integer"},
        "encoding": {"type": "string"},
        "step": {"type": "integer"},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
}


def _json_schema(cls) -> dict:
    """The JSON Schema of the exported objects of ``cls``: its fields (no ``schema``/``v``:
    the channel's schema names them), arrays as lists of numbers, and ``null`` allowed
    wherever the export writes one (optional fields, NaN and infinite numbers)."""
    js = cls.json_schema()
    js["properties"].pop("schema", None)
    js["properties"].pop("v", None)
    js["required"] = [r for r in js["required"] if r not in ("schema", "v")]
    for f in cls.FIELDS:
        p = js["properties"][f.name]
        if f.kind == "array":
            item: dict = {"type": "number"}
            if f.dtype.startswith("float"):
                item = {"type": ["number", "null"]}
            p = {
                "type": ["array", "null"] if f.optional else "array",
                "items": {"type": "array", "items": item} if f.cols else item,
                "description": f.doc,
            }
        elif f.kind == "float" or f.optional:
            p = {**p, "type": [p["type"], "null"]}
        js["properties"][f.name] = p
    return js


def _clean(v):
    if isinstance(v, np.ndarray):
        return (
            [_clean(x) for x in v.tolist()]
            if v.ndim > 1
            else [None if isinstance(x, float) and not math.isfinite(x) else x for x in v.tolist()]
        )
    if isinstance(v, float) and not math.isfinite(v):
        return None  # JSON has no NaN
    if isinstance(v, bytes):
        return base64.b64encode(v).decode()
    return v


def export_foxglove(src: str | Path, dst: str | Path) -> dict:
    """Rewrite ``src`` as ``dst``, one message at a time (memory does not grow with the
    file); returns the counts and whether the source was complete."""
    rec = ReadResult()
    messages = iter_recording(src, status=rec)
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    counts: dict[str, int] = {}
    skipped = 0
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="episervo")
        schema_ids: dict[str, int] = {}
        channels: dict[str, int] = {}
        for key, schema, log_t, pub_t, data in messages:
            cls = BY_SCHEMA.get(schema)
            if cls is None:
                skipped += 1
                continue
            try:
                msg = decode(data, cls)
            except MessageError:
                skipped += 1
                continue
            if cls is ImageMsg:
                name, js = "foxglove.RawImage", RAW_IMAGE_SCHEMA
                sec = int(msg.stamp)
                obj = {
                    "timestamp": {"sec": sec, "nsec": int((msg.stamp - sec) * 1e9)},
                    "frame_id": "camera",
                    "width": msg.width,
                    "height": msg.height,
                    "encoding": msg.encoding,
                    "step": msg.width * (1 if msg.encoding == "mono8" else 3),
                    "data": base64.b64encode(msg.data).decode(),
                }
            else:
                name, js = cls.SCHEMA, None
                obj = {fl.name: _clean(getattr(msg, fl.name)) for fl in cls.FIELDS}
            if name not in schema_ids:
                schema_ids[name] = w.register_schema(
                    name, "jsonschema", json.dumps(js or _json_schema(cls)).encode()
                )
            if key not in channels:
                channels[key] = w.register_channel(key, "json", schema_ids[name])
            w.add_message(
                channels[key], log_time=log_t, publish_time=pub_t, data=json.dumps(obj).encode()
            )
            counts[key] = counts.get(key, 0) + 1
        w.finish()
    return {
        "messages": sum(counts.values()),
        "channels": counts,
        "skipped": skipped + rec.undecodable_images,
        "source_complete": rec.complete,
    }
