"""A base's restart state on disk, in files that a full disk cannot take away.

:class:`RecordFile` is the primitive: one small JSON record in a file of fixed size
(:data:`RECORD_BYTES`), allocated when the file is made and then rewritten in place, so a
change never needs a new disk block (a recording that fills the disk cannot stop it; on a
copy-on-write file system it can, and the caller's fail-safe rule applies). Two files use it:

- the e-stop latch (:mod:`episervo.drivers.latch`), synced at every change, kept outside the
  run folder;
- :class:`BaseState`, the last pose, step and time, so a simulated base restarted within a
  launch resumes where it was (``services.base --state FILE``; written after every
  publication, not synced: losing it costs that data only).
"""

from __future__ import annotations

import errno
import json
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

#: the size of a record file, bytes: room for any latch reason and pose
RECORD_BYTES = 4096
_PAD = b" "


class RecordFile:
    """A JSON object in a file of exactly :data:`RECORD_BYTES`, padded with spaces, written
    in place with one ``pwrite`` (a crash leaves the old record or the new one: a record
    never spans a page). The file and its folder are made on first use (mode 0600) and its
    blocks allocated at once. Raises OSError when it cannot be made or allocated."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        try:
            size = os.fstat(fd).st_size
            if size < RECORD_BYTES:
                self._allocate(fd, size)
        except BaseException:
            os.close(fd)
            raise
        self.fd: int | None = fd

    @staticmethod
    def _allocate(fd: int, size: int) -> None:
        """The file's blocks, now (the padding written for real: no sparse holes), synced
        with its directory entry: from here on a write needs no new block."""
        try:
            os.posix_fallocate(fd, 0, RECORD_BYTES)
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                raise
        if size == 0:
            os.pwrite(fd, _PAD * RECORD_BYTES, 0)
        else:  # a shorter file (an older format): keep its bytes, pad the rest
            os.pwrite(fd, _PAD * (RECORD_BYTES - size), size)
        os.fsync(fd)

    def read(self) -> dict | None:
        """The record; None when the file holds none yet. ValueError when it holds
        something that is not one (a damaged file)."""
        assert self.fd is not None
        data = os.pread(self.fd, RECORD_BYTES + 1, 0)
        text = data.strip(b" \n\x00")
        if not text:
            return None
        try:
            rec = json.loads(text)
        except (ValueError, UnicodeDecodeError) as exc:
            raise ValueError(f"not a record ({exc})") from None
        if not isinstance(rec, dict):
            raise ValueError("not a record (a JSON object)")
        return rec

    def write(self, record: dict, sync: bool) -> None:
        """Replace the record in place; with ``sync``, on the disk before returning.
        ValueError if it does not fit; OSError as the disk says."""
        assert self.fd is not None
        data = json.dumps(record, allow_nan=False).encode() + b"\n"
        if len(data) > RECORD_BYTES:
            raise ValueError(f"record of {len(data)} bytes does not fit in {RECORD_BYTES}")
        if os.pwrite(self.fd, data.ljust(RECORD_BYTES, _PAD), 0) != RECORD_BYTES:
            raise OSError(errno.EIO, f"short write to {self.path}")
        if sync:
            os.fdatasync(self.fd)

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


@dataclass
class BaseState:
    """pose: (x m, y m, theta rad) last published; seq, t: the step and time (s) of that
    publication."""

    pose: list[float] | None = None
    seq: int = 0
    t: float = 0.0

    @classmethod
    def from_record(cls, rec: dict) -> "BaseState":
        """ValueError for a record of the wrong shape."""
        known = {f.name for f in fields(cls)}
        try:
            st = cls(**{k: v for k, v in rec.items() if k in known})
            pose = None if st.pose is None else [float(v) for v in st.pose]
            if pose is not None and len(pose) != 3:
                raise ValueError(f"pose of {len(pose)} values")
            return cls(pose, int(st.seq), float(st.t))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"not a base state ({exc})") from None

    def record(self) -> dict:
        return asdict(self)
