"""Split recordings as one: the parts a recorder wrote (``session.mcap``, then
``session_001.mcap``, ``session_002.mcap``, ...: :func:`episervo.recording.split_name`)
found from a folder, the first part or several parts, read in order, described together.

A recorder starts the next part with the first message past the previous one's window, so
reading the parts one after the other gives every message in the order it was written
(receive time), nothing lost or repeated at a boundary.
"""

from __future__ import annotations

import glob
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

from .clocks import clocks_summary
from .errors import RecordingError
from .info import recording_info
from .reader import ReadResult, RecordedMessage, iter_recording, open_checked
from .writer import split_name

#: a key's clock when a part does not say it
_UNSTATED = ("unknown", "none")
#: ``<stem>_<NNN>`` of a later part (three digits or more)
_LATER = re.compile(r"^(?P<stem>.+)_(?P<i>\d{3,})$")


def _later_parts(first: Path) -> list[tuple[int, Path]]:
    """(index, path) of every file beside ``first`` named as one of its later parts."""
    out = []
    for p in first.parent.glob(f"{glob.escape(first.stem)}_*{first.suffix}"):
        m = _LATER.match(p.stem)
        if m and m["stem"] == first.stem and p.is_file():
            out.append((int(m["i"]), p))
    return sorted(out)


def _set_of(first: Path) -> list[Path]:
    """``first`` and its later parts, in order; RecordingError for a part missing between
    two that exist (the parts on either side of it can be read apart, never as one)."""
    parts, i = [first], 1
    while split_name(first, i).is_file():
        parts.append(split_name(first, i))
        i += 1
    beyond = [p for k, p in _later_parts(first) if k > i]
    if beyond:
        raise _gap(split_name(first, i), parts, beyond[0], str(first))
    return parts


def _gap(missing: Path, before: list[Path], after: Path, path: str | None) -> RecordingError:
    """The refusal of a set with part ``missing`` absent between ``before`` (the parts up to
    it) and ``after``: the parts on either side of it can be read, never as one."""
    if len(before) > 1:
        fix = (
            f"name {before[0].name} ... {before[-1].name} to read the parts before it as "
            "one, and the later ones apart"
        )
    elif _LATER.match(before[0].stem):  # a later part named alone is read alone
        fix = "read the parts on either side of it apart"
    else:  # a first part named alone brings its later parts
        fix = f"read the later parts apart ({before[0].name} alone once they are moved aside)"
    return RecordingError(
        f"{missing.name} is missing between {before[-1].name} and {after.name}; {fix}", path
    )


def _is_later_part(p: Path, names: set[str]) -> bool:
    m = _LATER.match(p.stem)
    return m is not None and f"{m['stem']}{p.suffix}" in names


def recording_parts(spec: str | Path | Sequence[str | Path]) -> list[Path]:
    """The ordered parts of the recording ``spec`` names, for every reading command:

    - a folder: the one split set in it (RecordingError if it holds none or several);
    - a file: that file and, when it is a set's first part, its later parts;
    - several files: those parts, ordered by their part number when they are parts of one
      set and their numbers follow on (else RecordingError: several recordings are not
      one, and a part not named, or missing, between two named ones is named).

    Opening problems of a part (missing, a directory, not MCAP) raise RecordingError."""
    specs = [spec] if isinstance(spec, (str, Path)) else list(spec)
    if not specs:
        raise RecordingError("no recording named")
    paths = [Path(s) for s in specs]
    if len(paths) == 1:
        p = paths[0]
        if p.is_dir():
            mcaps = sorted(q for q in p.glob("*.mcap") if q.is_file())
            names = {q.name for q in mcaps}
            firsts = [q for q in mcaps if not _is_later_part(q, names)]
            if not firsts:
                raise RecordingError("is a directory holding no .mcap recording", str(p))
            if len(firsts) > 1:
                raise RecordingError(
                    f"holds {len(firsts)} recordings ({', '.join(q.name for q in firsts)}); "
                    "name one of them",
                    str(p),
                )
            parts = _set_of(firsts[0])
        else:
            parts = _set_of(p) if p.is_file() else [p]
    else:
        for p in paths:
            if p.is_dir():
                raise RecordingError("is a directory; name a folder alone, or only files", str(p))
        parts = _ordered(paths)
    for p in parts:
        open_checked(p).close()
    return parts


def _ordered(paths: list[Path]) -> list[Path]:
    """Several named parts, in the set's order; the same part twice counts once."""
    unique = list(dict.fromkeys(p.resolve() for p in paths))
    keyed = []
    for p in unique:
        m = _LATER.match(p.stem)
        keyed.append(
            ((p.parent, m["stem"], p.suffix), int(m["i"]), p)
            if m
            else ((p.parent, p.stem, p.suffix), 0, p)
        )
    groups = {k for k, _, _ in keyed}
    if len(groups) > 1:
        # "a.mcap a_001.mcap" share the stem a; anything else is another recording
        raise RecordingError(
            f"{', '.join(p.name for p in unique)} are not the parts of one split recording "
            "(NAME.mcap, NAME_001.mcap, ...); read them one at a time"
        )
    keyed.sort(key=lambda k: k[1])
    (parent, stem, suffix), _, _ = keyed[0]
    first = parent / f"{stem}{suffix}"
    for (_, i, p), (_, j, q) in zip(keyed, keyed[1:]):
        if j == i + 1:
            continue
        # parts with a gap would be read, counted and spanned as one recording, complete:
        # refused, as a folder with a part missing is
        absent = [split_name(first, k) for k in range(i + 1, j)]
        lost = next((n for n, a in enumerate(absent) if not a.is_file()), None)
        if lost is not None:  # the parts before it: those named and those beside them
            before = [r for _, k, r in keyed if k <= i] + absent[:lost]
            after = next((a for a in absent[lost + 1 :] if a.is_file()), q)
            raise _gap(absent[lost], before, after, None)
        raise RecordingError(
            f"{absent[0].name} is not named between {p.name} and {q.name}; name every part "
            f"from {keyed[0][2].name} to {keyed[-1][2].name} to read them as one"
        )
    return [p for _, _, p in keyed]


def set_name(spec: str | Path | Sequence[str | Path]) -> str:
    """A recording's name in messages and summaries: its path, or its first part's path and
    how many parts follow."""
    if isinstance(spec, (str, Path)):
        return str(spec)
    parts = [str(p) for p in spec]
    return parts[0] if len(parts) == 1 else f"{parts[0]} (+{len(parts) - 1} parts)"


def iter_parts(
    parts: Sequence[str | Path], decode_images: bool = True, status: ReadResult | None = None
) -> Iterator[RecordedMessage]:
    """The messages of every part, one part after the other (:func:`iter_recording` of
    each); ``status`` holds the whole set's: complete only if every part is, each damaged
    chunk and truncation named with its part. Every part is checked to open now."""
    paths = [Path(p) for p in parts]
    for p in paths:
        open_checked(p).close()
    res = status if status is not None else ReadResult()
    res.decode_images = decode_images
    return _chain(paths, decode_images, res)


def _chain(paths: list[Path], decode_images: bool, res: ReadResult) -> Iterator[RecordedMessage]:
    notes = []
    for p in paths:
        r = ReadResult()
        yield from iter_recording(p, decode_images, r)
        res.complete = res.complete and r.complete
        res.undecodable_images += r.undecodable_images
        res.damaged_chunks += [{"part": p.name, **d} for d in r.damaged_chunks]
        if r.truncated_reason:
            many = len(paths) > 1
            notes.append(f"{p.name}: {r.truncated_reason}" if many else r.truncated_reason)
    res.truncated_reason = "; ".join(notes)


def set_info(parts: Sequence[str | Path], verify: bool = False) -> dict:
    """:func:`episervo.recording.recording_info` of the parts as one recording: counts and
    bytes summed, one duration (first message of the first part to the last of the last),
    each key's rate over that span, complete and verified only if every part is, damaged
    chunks and truncations named with their part; ``parts`` lists the files."""
    infos = [recording_info(p, verify) for p in parts]
    if len(infos) == 1:
        return {**infos[0], "parts": [infos[0]["path"]]}
    chans: dict[str, dict] = {}
    for info in infos:
        for key, c in info["channels"].items():
            m = chans.get(key)
            if m is None:
                chans[key] = dict(c)
                continue
            m["count"] += c["count"]
            m["schema"] = m["schema"] or c["schema"]
            if c["clock"] != m["clock"] and c["clock"] not in _UNSTATED:
                m["clock"] = c["clock"] if m["clock"] in _UNSTATED else "mixed"
            for k, pick in (("first_ns", min), ("last_ns", max)):
                vals = [v for v in (m.get(k), c.get(k)) if v is not None]
                m[k] = pick(vals) if vals else None
    for c in chans.values():
        t0, t1 = c.get("first_ns"), c.get("last_ns")
        span = (t1 - t0) / 1e9 if t0 is not None and t1 is not None else 0.0
        c["rate_hz"] = (c["count"] - 1) / span if span > 0 else 0.0
    starts = [i["start_ns"] for i in infos if i.get("start_ns") is not None]
    ends = [i["end_ns"] for i in infos if i.get("end_ns") is not None]
    stated = {k: c["clock"] for k, c in chans.items() if c["clock"] != "unknown"}
    return {
        "path": infos[0]["path"],
        "parts": [i["path"] for i in infos],
        "size_bytes": sum(i["size_bytes"] for i in infos),
        "messages": sum(i["messages"] for i in infos),
        "duration_s": (max(ends) - min(starts)) / 1e9 if starts and ends else 0.0,
        "start_ns": min(starts, default=None),
        "end_ns": max(ends, default=None),
        "complete": all(i["complete"] for i in infos),
        "verified": all(i["verified"] for i in infos),
        "truncated": "; ".join(
            f"{Path(i['path']).name}: {i['truncated']}" for i in infos if i["truncated"]
        ),
        "damaged_chunks": [
            {"part": Path(i["path"]).name, **d} for i in infos for d in i["damaged_chunks"]
        ],
        "unknown_schemas": sorted({s for i in infos for s in i["unknown_schemas"]}),
        "clocks": clocks_summary(stated) if stated else "not stated (an older recorder)",
        # each node's parameters as the last part states them
        "params": {n: v for i in infos for n, v in (i.get("params") or {}).items()},
        # a recorder states what it missed, over the whole set, in the last part it closes
        "missed": next((i["missed"] for i in reversed(infos) if i.get("missed") is not None), None),
        "channels": chans,
    }
