"""``episervo info`` and ``--verify``: what a recording holds (each key's schema, count, rate
and clock; duration, size, completeness; what the recorder missed; every node's parameters),
from the summary section alone when the file was closed cleanly, else by reading every
message and checking every chunk."""

from __future__ import annotations

import os
from pathlib import Path

from ..messages import BY_SCHEMA, MessageError, peek_header
from .clocks import CLOCKS_METADATA, clock_of, clocks_summary
from .loss import MISSED_METADATA
from .loss import from_metadata as missed_from_metadata
from .params import PARAMS_METADATA, latest_params
from .params import from_metadata as params_from_metadata
from .reader import read_recording
from .summary import message_index, metadata, read_summary, summary_intact, summary_of


def recording_info(path: str | Path, verify: bool = False) -> dict:
    """channels (key -> schema, count, rate Hz), duration, size, completeness.

    A file that was closed cleanly is described from its summary section alone (well under
    a second for a gigabyte): ``complete`` then means that, and ``verified`` is False.
    ``verify`` (and any file without a usable summary: a killed writer's) reads every
    chunk and checks its CRC, listing the damaged ones. ``missed``: what the recorder
    stated it missed at its close, by numbered key (None when the file does not say)."""
    p = Path(path)
    info = None if verify else _summary_info(p) if p.is_file() else None
    if info is None:
        info = {**_read_info(p), "missed": _stated_missed(p)}
    return {"path": str(path), "size_bytes": os.path.getsize(path), **info}


def _rates(chans: dict[str, dict]) -> None:
    """Each channel's ``first``/``last`` receive times from the summary (ns, None: not
    known) become its ``rate_hz`` over that span and ``first_ns``/``last_ns``."""
    for c in chans.values():
        t0, t1 = c.pop("first"), c.pop("last")
        span = (t1 - t0) / 1e9 if t0 is not None and t1 is not None else 0.0
        c["rate_hz"] = (c["count"] - 1) / span if span > 0 else 0.0
        c["first_ns"], c["last_ns"] = t0, t1


def _summary_channels(f, summary) -> dict[str, dict]:
    """key -> schema, count, first and last receive times, from the summary's statistics and
    the message indexes of the first and last chunk that hold each channel."""
    st = summary.statistics
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
    chans: dict[str, dict] = {}
    for cid, ch in summary.channels.items():
        n = st.channel_message_counts.get(cid, 0)
        sc = summary.schemas.get(ch.schema_id)
        c = chans.setdefault(ch.topic, {"schema": "", "count": 0, "first": None, "last": None})
        c["count"] += n
        if sc is not None and not c["schema"]:
            c["schema"] = sc.name
        holding = [k for k in chunks if cid in k.message_index_offsets]
        if not holding:
            continue
        first = message_index(f, holding[0].message_index_offsets[cid])
        last = message_index(f, holding[-1].message_index_offsets[cid])
        if first and last:
            t0, t1 = min(t for t, _ in first), max(t for t, _ in last)
            c["first"] = t0 if c["first"] is None else min(c["first"], t0)
            c["last"] = t1 if c["last"] is None else max(c["last"], t1)
    return chans


def _summary_info(path: Path) -> dict | None:
    """What the summary section says (no chunk is read): None without a usable one (none,
    or one whose CRC fails). Each channel's rate comes from its first and last message
    times, read from the message indexes of the first and last chunk that hold it."""
    with open(path, "rb") as f:
        if not summary_intact(f, path.stat().st_size):
            return None
        f.seek(0)
        summary = read_summary(f)
        if summary is None or summary.statistics is None:
            return None
        chans = _summary_channels(f, summary)
        names = {s.name for s in summary.schemas.values()}
        meta = metadata(f, summary)
    st = summary.statistics
    clocks = meta.get(CLOCKS_METADATA, {})
    for key, c in chans.items():
        c["clock"] = clocks.get(key, "unknown")
    _rates(chans)
    return {
        "messages": st.message_count,
        "duration_s": (st.message_end_time - st.message_start_time) / 1e9
        if st.message_count
        else 0.0,
        "start_ns": st.message_start_time if st.message_count else None,
        "end_ns": st.message_end_time if st.message_count else None,
        "complete": True,
        "verified": False,
        "truncated": "",
        "damaged_chunks": [],
        "unknown_schemas": sorted(n for n in names if n and n not in BY_SCHEMA),
        "clocks": clocks_summary(clocks) if clocks else "not stated (an older recorder)",
        "missed": _missed_of(meta),
        "params": params_from_metadata(meta.get(PARAMS_METADATA, {})),
        "channels": chans,
    }


def _missed_of(meta: dict[str, dict[str, str]]) -> dict | None:
    return missed_from_metadata(meta[MISSED_METADATA]) if MISSED_METADATA in meta else None


def _stated_missed(path: Path) -> dict | None:
    """What the recorder stated it missed (:mod:`episervo.recording.loss`), or None: no
    summary (a killed writer), or no such record."""
    try:
        with open(path, "rb") as f:
            summary = summary_of(f)
            meta = metadata(f, summary) if summary is not None else {}
    except (OSError, ValueError):
        return None
    return _missed_of(meta)


def _read_info(path: Path) -> dict:
    """:func:`recording_info` by reading every message (and checking every chunk)."""
    r = read_recording(path, decode_images=False)
    chans: dict[str, dict] = {}
    t_min = min((m.log_time_ns for m in r.messages), default=0)
    t_max = max((m.log_time_ns for m in r.messages), default=0)
    clocks: dict[str, str] = {}
    for key, schema, t, _, data in r.messages:
        c = chans.setdefault(key, {"schema": schema, "count": 0, "first": t, "last": t})
        c["count"] += 1
        c["last"] = t
        if schema and not c["schema"]:
            c["schema"] = schema
        try:  # publish time is the stamp, unless the message had none
            k = clock_of(peek_header(data)[2])
        except MessageError:
            k = "none"
        clocks[key] = k if clocks.get(key) in (None, k) else "mixed"
    for key, c in chans.items():
        c["clock"] = clocks.get(key, "none")
    for c in chans.values():
        c["first_ns"], c["last_ns"] = c.pop("first"), c.pop("last")
        span = (c["last_ns"] - c["first_ns"]) / 1e9
        c["rate_hz"] = (c["count"] - 1) / span if span > 0 else 0.0
    unknown = sorted({m.schema for m in r.messages if m.schema and m.schema not in BY_SCHEMA})
    return {
        "messages": len(r.messages),
        "duration_s": (t_max - t_min) / 1e9,
        "start_ns": t_min if r.messages else None,
        "end_ns": t_max if r.messages else None,
        "complete": r.complete,
        "verified": True,
        "truncated": r.truncated_reason,
        "damaged_chunks": r.damaged_chunks,
        "unknown_schemas": unknown,
        "clocks": clocks_summary(clocks),
        "params": latest_params((m.schema, m.payload) for m in r.messages),
        "channels": chans,
    }
