"""A recorder's queue and writer thread: Zenoh callbacks only :meth:`WriteQueue.put`, one
thread compresses and writes, and every message that is not written is counted, by why
(:class:`episervo.recording.loss.Missed`): the queue at its limit, a write that failed, one
left out by the image policy, one that came after the writer finished."""

from __future__ import annotations

import queue
import threading
from typing import Callable

from .loss import MISSED_METADATA, Missed
from .writer import McapRecorder, SplitRecorder

#: the default limit of the bytes received and not yet written (a slow disk's backlog)
MAX_QUEUE_BYTES = 1024 * 10**6


class WriteQueue:
    """rec: the file(s) written. lock: held for every count (the node's counters lock, under
    which its status reads them). warn(counter, fmt, *args): count an event and log it (the
    node's ``warn_counted``). max_bytes: the backlog limit; a message that would pass it is
    dropped and counted (``queue_full``)."""

    def __init__(
        self,
        rec: McapRecorder | SplitRecorder,
        lock: threading.Lock,
        warn: Callable[..., None],
        max_bytes: int = MAX_QUEUE_BYTES,
    ):
        if not max_bytes > 0:
            raise ValueError(f"the queue limit must be > 0 bytes, got {max_bytes!r}")
        self.rec, self.lock, self.warn, self.max_bytes = rec, lock, warn, max_bytes
        self.missed = Missed()
        self.bytes = self.queued_bytes = 0  # received; received and not yet written
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._write, name="mcap-writer", daemon=True)
        self._finished = threading.Event()
        self._finish_lock = threading.Lock()

    def start(self) -> None:
        self._thread.start()

    def put(self, key: str, data: bytes, t_ns: int) -> bool:
        """Queue one received message; False (counted) when it cannot be: the queue is at
        its limit, or the writer has finished."""
        with self.lock:
            self.missed.received(key, data)
            self.bytes += len(data)
            why = (
                "after_close"
                if self._finished.is_set()
                else "queue_full"
                if self.queued_bytes + len(data) > self.max_bytes
                else None
            )
            if why is None:
                self.queued_bytes += len(data)
                self._q.put((key, data, t_ns))
                return True
            self.missed.dropped(key, why)
        self.warn(why, "%s not recorded: %s", key, why.replace("_", " "))
        return False

    def _write(self) -> None:
        while (item := self._q.get()) is not None:
            key, data, t_ns = item
            try:  # one bad message must not end the recording
                written = self.rec.write(key, data, t_ns)
                why = None
            except Exception as exc:
                written, why = False, "write_error"
                self.warn("write_errors", "cannot record on %s: %s", key, exc)
            with self.lock:
                self.queued_bytes -= len(data)
                if why is not None:
                    self.missed.dropped(key, why)
                elif not written:
                    self.missed.left_out(key)

    def finish(self) -> None:
        """Write what is queued, then close the file with the account of what was missed
        (MCAP metadata ``episervo.missed``); anything put after this is counted
        ``after_close``. Idempotent."""
        with self._finish_lock:
            if self._finished.is_set():
                return
            with self.lock:
                self._finished.set()
            if self._thread.ident is not None:  # started
                self._q.put(None)
                self._thread.join()
            with self.lock:
                meta = self.missed.metadata()
            self.rec.close({MISSED_METADATA: meta})

    def status(self, wall_s: float) -> dict:
        """The recorder status's account after ``wall_s`` seconds: ``bytes`` received,
        ``write_rate_MBps``, ``queued_bytes`` (received, not yet written: what a crash now
        would lose beyond its chunk), ``missed`` (the total by numbered key), ``missed_why``
        (:meth:`Missed.summary`), ``answer_gaps``."""
        with self.lock:
            summary = self.missed.summary()
            return {
                "bytes": self.bytes,
                "write_rate_MBps": round(self.bytes / wall_s / 1e6, 3) if wall_s > 0 else None,
                "queued_bytes": self.queued_bytes,
                "missed": {k: s["missed"] for k, s in summary.items() if s["missed"]},
                "missed_why": summary,
                "answer_gaps": self.missed.seq.answer_gaps,
            }
