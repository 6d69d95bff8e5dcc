"""A base's restart state on disk, in files that a full disk cannot take away.

:class:`RecordFile` is the primitive: one small JSON record in a file of fixed size
(:data:`RECORD_BYTES`), allocated when the file is made and then rewritten in place, so a
change never needs a new disk block (a recording that fills the disk cannot stop it; on a
copy-on-write file system it can, and the caller's fail-safe rule applies). Two files use it:

- the e-stop latch (:mod:`episervo.drivers.latch`), synced at every change, kept outside the
  run folder;
- :class:`BaseState`, the last pose, step and time, so a simulated base restarted within a
  launch resumes where it was (``episervo_services.base --state FILE``; written after every
  publication, not synced: losing it costs that data only; a realtime base writes it on a
  thread of its own, :class:`LatestWriter`, so a slow disk never stalls its control loop).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import threading
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Callable

#: the size of a record file, bytes: room for any latch reason and pose
RECORD_BYTES = 4096
_PAD = b" "


class RecordFile:
    """A JSON object in a file of exactly :data:`RECORD_BYTES`, padded with spaces, written
    in place with one ``pwrite`` (a crash leaves the old record or the new one: a record
    never spans a page). A missing file is made whole or not at all (allocated, holding
    ``initial``, synced, then linked under its name; its folder made too, mode 0600), so a
    file under that name always holds a record; ``created`` says this one made it. With
    ``exclusive`` it takes an exclusive ``flock`` on the file until :meth:`close`, before it
    writes anything (BlockingIOError when another open file holds it; :func:`lock_holder`
    names that process). Raises OSError when it cannot be made."""

    def __init__(self, path: str | Path, initial: dict | None = None, exclusive: bool = False):
        self.path = Path(path)
        self.created = False
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CLOEXEC)
        except FileNotFoundError:
            fd = self._create(initial or {})
        try:
            if exclusive:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            size = os.fstat(fd).st_size
            if size < RECORD_BYTES:  # a shorter file (an older format): pad it in place
                _allocate(fd)
                os.pwrite(fd, _PAD * (RECORD_BYTES - size), size)
                os.fsync(fd)
        except BaseException:
            os.close(fd)
            raise
        self.fd: int | None = fd

    def _create(self, initial: dict) -> int:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.new{os.getpid()}")
        fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o600)
        try:
            try:
                _allocate(fd)
                os.pwrite(fd, _record_bytes(initial), 0)
                os.fsync(fd)
                os.link(tmp, self.path)  # never over a file another process just made
                linked = True
            except FileExistsError:
                linked = False
            finally:
                tmp.unlink()
            if linked:
                _sync_dir(self.path.parent)
                self.created = True
                return fd
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)  # made meanwhile by another process: that one
        return os.open(self.path, os.O_RDWR | os.O_CLOEXEC)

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
        if os.pwrite(self.fd, _record_bytes(record), 0) != RECORD_BYTES:
            raise OSError(errno.EIO, f"short write to {self.path}")
        if sync:
            os.fdatasync(self.fd)

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def _encoded(record: dict) -> bytes:
    return json.dumps(record, allow_nan=False).encode() + b"\n"


def fits(record: dict) -> bool:
    """``record`` fits in a record file (encoded, escapes and all)."""
    return len(_encoded(record)) <= RECORD_BYTES


def _record_bytes(record: dict) -> bytes:
    data = _encoded(record)
    if len(data) > RECORD_BYTES:
        raise ValueError(f"record of {len(data)} bytes does not fit in {RECORD_BYTES}")
    return data.ljust(RECORD_BYTES, _PAD)


def lock_holder(path: str | Path) -> int | None:
    """The pid of the process holding a ``flock`` on ``path`` (read from ``/proc/locks``),
    None when it cannot be told."""
    try:
        st = os.stat(path)
        want = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return None
    for line in lines:  # "1: FLOCK  ADVISORY  WRITE 1234 fd:01:5678 0 EOF"
        parts = line.split()
        if "FLOCK" in parts and "->" not in parts and want in parts:
            pid = parts[parts.index(want) - 1]
            return int(pid) if pid.isdigit() else None
    return None


def _allocate(fd: int) -> None:
    """The file's :data:`RECORD_BYTES` of blocks, now (written for real after this: no
    sparse holes); from here on a write needs no new block."""
    try:
        os.posix_fallocate(fd, 0, RECORD_BYTES)
    except OSError as exc:
        if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
            raise


def _sync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class LatestWriter:
    """Calls ``write(record)`` on a thread of its own with the newest record :meth:`put`
    gave it (older ones not yet written are skipped), so the caller never waits for the
    disk. :meth:`close` writes the last one and ends the thread (waits at most
    ``timeout_s``)."""

    def __init__(self, write: Callable[[dict], None], name: str = "state-writer"):
        self._write = write
        self._cv = threading.Condition()
        self._next: dict | None = None
        self._closing = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def put(self, record: dict) -> None:
        with self._cv:
            self._next = record
            self._cv.notify()

    def _loop(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._next is not None or self._closing)
                rec, self._next = self._next, None
                if rec is None:
                    return  # closing, nothing left
            self._write(rec)

    def close(self, timeout_s: float = 5.0) -> None:
        with self._cv:
            self._closing = True
            self._cv.notify()
        self._thread.join(timeout_s)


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
