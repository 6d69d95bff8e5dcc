"""``episervo export foxglove``: a recording rewritten for Foxglove, through the Foxglove SDK.

Two kinds of channels, both streamed one message at a time (memory does not grow with the
file):

- the live view's channels (:mod:`episervo.foxglove.scene`): images as
  ``foxglove.CompressedImage`` (compressed recordings pass through, raw ones are encoded),
  feature and bi-conic annotations, frame transforms, the scene with the robot's path, and
  JSON plot channels for the controller, tracker, command and odometry;
- every episervo message as JSON on its own key (arrays as lists of numbers, ``null`` for NaN),
  with the JSON Schema of its fields, so that any field can be plotted.

Foxglove messages are encoded by the SDK as protobuf with the schemas it ships.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence
from pathlib import Path

import foxglove
import numpy as np

from ..messages import (
    BY_SCHEMA,
    CompressedImageMsg,
    CompressedVideoMsg,
    ImageMsg,
    MatchesMsg,
    MessageError,
    decode,
)
from ..recording import ReadResult, RecordingError, iter_recording
from .plots import plot_schema
from .scene import SCENE_PERIOD_S, SceneBuilder, ViewOptions
from .sink import ChannelSink

IMAGE_TYPES = (ImageMsg, CompressedImageMsg, CompressedVideoMsg)

#: the exported scene (robot and path) is refreshed at most this often, in recording time
SCENE_PERIOD_NS = int(SCENE_PERIOD_S * 1e9)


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


def json_object(msg) -> dict:
    """The exported JSON object of one episervo message: its fields, cleaned for JSON."""
    return {fl.name: _clean(getattr(msg, fl.name)) for fl in type(msg).FIELDS}


def robot_of(key: str) -> str | None:
    """``episervo/<robot>/...`` -> robot (None for a key outside the namespace)."""
    parts = key.split("/")
    return parts[1] if len(parts) > 2 and parts[0] == "episervo" else None


class _Exporter:
    def __init__(self, sink: ChannelSink, options: ViewOptions):
        self.sink, self.options = sink, options
        self.scenes: dict[str, SceneBuilder] = {}
        self.scene_due: dict[str, int] = {}
        self.json_schemas: dict[str, dict] = {}

    def schema(self, topic: str) -> dict:
        if topic in self.json_schemas:
            return self.json_schemas[topic]
        return plot_schema(topic)

    def add(self, key: str, msg, t: int) -> None:
        robot = robot_of(key)
        if not isinstance(msg, IMAGE_TYPES):
            self.json_schemas.setdefault(key, _json_schema(type(msg)))
            self.sink.log([(key, json_object(msg))], t)
        if robot is None:
            return
        b = self.scenes.get(robot)
        if b is None:
            b = self.scenes[robot] = SceneBuilder(robot, self.options)
            self.scene_due[robot] = t
        suffix = key[len(f"episervo/{robot}/") :]
        if isinstance(msg, IMAGE_TYPES):
            out = b.image(msg, name=suffix)
        else:
            out = b.feed(suffix, msg)
            if isinstance(msg, MatchesMsg):
                out += b.annotations(msg)
        if t >= self.scene_due[robot] and b.odom is not None:
            out += b.scene(b.odom.stamp)
            self.scene_due[robot] = t + SCENE_PERIOD_NS
        self.sink.log(out, t)

    def finish(self, t: int) -> None:
        for b in self.scenes.values():
            if b.odom is not None:
                self.sink.log(b.scene(b.odom.stamp), t)


def export_foxglove(
    src: str | Path | Sequence[str | Path],
    dst: str | Path,
    options: ViewOptions | None = None,
    force: bool = False,
) -> dict:
    """Rewrite ``src`` as ``dst`` (see the module docstring), one message at a time; returns
    the counts per channel and whether the source was complete. ``dst`` is not overwritten
    unless ``force``."""
    rec = ReadResult()
    messages = iter_recording(src, status=rec, decode_images=False)
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    ctx = foxglove.Context()
    ex: _Exporter
    sink = ChannelSink(ctx, lambda topic: ex.schema(topic))
    ex = _Exporter(sink, options or ViewOptions())
    sources = list(src) if isinstance(src, (list, tuple)) else [src]
    if dst.resolve() in {Path(q).resolve() for q in sources}:
        raise RecordingError("the output is the recording itself", str(dst))
    skipped, last_t = 0, 0
    errors: dict[str, int] = {}
    writer = foxglove.open_mcap(dst, allow_overwrite=force, context=ctx)
    try:
        for key, schema, log_t, _pub_t, data in messages:
            cls = BY_SCHEMA.get(schema)
            if cls is None:
                skipped += 1
                continue
            try:
                msg = decode(data, cls)
                ex.add(key, msg, log_t)
            except MessageError:
                skipped += 1
                continue
            except (ValueError, TypeError) as exc:  # e.g. a second message type on a topic
                skipped += 1
                errors[f"{key}: {type(exc).__name__}: {exc}"[:200]] = 1
                continue
            last_t = max(last_t, log_t)
        ex.finish(last_t)
    finally:
        writer.close()
        sink.close()
    return {
        "messages": sum(sink.counts.values()),
        "channels": dict(sink.counts),
        "skipped": skipped + rec.undecodable_images,
        "errors": list(errors)[:10],
        "source_complete": rec.complete,
    }
