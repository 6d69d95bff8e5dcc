"""``episervo recover``: every intact message of a damaged or truncated recording copied into
a new, complete one."""

from __future__ import annotations

from pathlib import Path

from .errors import RecordingError
from .reader import ReadResult, iter_recording
from .writer import McapRecorder


def recover_recording(src: str | Path, dst: str | Path) -> dict:
    """Copy every intact message of ``src`` into a new, complete recording ``dst``."""
    if Path(dst).exists():
        raise RecordingError("exists; recover writes a new file", str(dst))
    res = ReadResult()
    messages = iter_recording(src, decode_images=False, status=res)  # opening errors first
    out = McapRecorder(dst)
    n = 0
    for m in messages:
        out.write(m.key, m.payload, m.log_time_ns)
        n += 1
    out.close()
    return {
        "messages": n,
        "damaged_chunks": res.damaged_chunks,
        "source_complete": res.complete,
        "source_problem": res.truncated_reason,
    }
