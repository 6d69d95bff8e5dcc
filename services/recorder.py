"""Recorder node: subscribe under the robot namespace and write every message to MCAP as it
was on the wire (see episervo.recording). Callbacks only enqueue; a writer thread compresses
and writes (episervo.recording.queue_writer), so a slow disk never stalls Zenoh delivery; every
message on a numbered key that is published and not recorded is counted, by why
(episervo.recording.loss)."""

from __future__ import annotations

import argparse
import json
import logging
import queue
import threading
import time
from dataclasses import dataclass

from episervo.argtypes import positive_arg
from episervo.errors import ConfigError, MessageError
from episervo.messages import decode_any
from episervo.recording import (
    IMAGE_FORMATS,
    ImagePolicy,
    McapRecorder,
    SplitRecorder,
    split_name,
)
from episervo.recording.loss import PUBLISHERS, Missed
from episervo.recording.queue_writer import MAX_QUEUE_BYTES, WriteQueue
from episervo.runtime import Node, node_parser, run_node
from episervo.runtime.counters import counters_path, read_counters
from episervo.runtime.timing import process_usage

log = logging.getLogger("episervo")


#: a recorder stopped by a signal gets this long to write what it has queued before it exits
RECORDER_GRACE_S = 60.0


def check_output(output: str, force: bool) -> None:
    """An existing first file is kept unless ``force``; a directory is never written."""
    first = split_name(output, 0)
    if first.exists() and not force:
        raise ConfigError(f"{first} exists; give another -o, or --force to overwrite it")
    if first.is_dir():
        raise ConfigError(f"{first} is a directory")


@dataclass(frozen=True, kw_only=True)
class RecorderOptions:
    """What a recorder runs with (its entry function builds it from the command line).

    output: the file (a split set's first). keys: the key expressions (empty: everything
    under the robot's namespace). split_duration_s, split_mb: a new file every so many
    seconds or megabytes (None: never). images: what becomes of camera images (None: kept as
    on the wire). force: overwrite an existing output. router_timeout_s: how long to wait for
    a router at start. max_queue_bytes: received and not yet written at most."""

    output: str = "session.mcap"
    keys: tuple[str, ...] = ()
    split_duration_s: float | None = None
    split_mb: float | None = None
    images: ImagePolicy | None = None
    compression: str = "zstd"
    name: str = "recorder"
    force: bool = False
    router_timeout_s: float = 10.0
    max_queue_bytes: int = MAX_QUEUE_BYTES


class RecorderNode(Node):
    """Every message to MCAP (the module docstring); ``options``, or its fields by name."""

    def __init__(self, opt, stop=None, options: RecorderOptions | None = None, **fields):
        o = self.options = options or RecorderOptions(**fields)
        super().__init__(o.name, opt, stop)
        check_output(o.output, o.force)
        self.key_exprs = o.keys or (f"{self.keys.root}/**",)
        self.t_start, self.t_wall_start = time.monotonic(), time.time()
        self.out: WriteQueue | None = None
        self.desired_seen: set[int] = set()
        self.tracker_seen = threading.Event()
        self.lives: PublisherLives | None = None
        self.subs: list = []

    def _on_message(self, key: str, data: bytes, t_ns: int) -> bool:
        """Queue one message for the writer; False for a desired image already recorded
        (it may come both published and as the reply to the recorder's query)."""
        if key == self.keys.matches and not self.tracker_seen.is_set():
            self.tracker_seen.set()
        elif key == self.keys.desired:
            with self.counters.lock:
                if hash(data) in self.desired_seen:
                    return False
                self.desired_seen.add(hash(data))
        self.counters.inc("received")
        try:  # recorded as it came all the same: the recording keeps what travelled
            decode_any(data)
        except MessageError as exc:
            self.warn_counted(
                self.malformed_counter(key), "malformed message on %s: %s (recorded)", key, exc
            )
        assert self.out is not None  # subscribed once the queue exists
        self.out.put(key, data, t_ns)
        return True

    def setup(self) -> None:
        # nothing to record without a router: say so instead of writing an empty file
        self.need_router(self.options.router_timeout_s)
        self.rec = open_output(self.options)
        limit = self.options.max_queue_bytes
        self.out = WriteQueue(self.rec, self.counters.lock, self.warn_counted, limit)
        self.at_exit(self.out.finish)  # the file is closed whatever failed
        self.out.start()
        if self.key_exprs == (f"{self.keys.root}/**",):  # every publisher's count is known
            # before subscribing (all received is then published since) and before the
            # token (a launch starts the publishers once it sees it)
            self.lives = PublisherLives(self, self.out.missed, self.t_wall_start)
            self.lives.start()
        self.subs = [self.subscribe_bytes(k, self._on_message) for k in self.key_exprs]
        if self.key_exprs == (f"{self.keys.root}/**",):
            # the desired image is published once, and a new subscriber's route can miss it:
            # a recorder asks for it at start and again at the tracker's first frame
            self._thread(self._ask_desired, "ask-desired")
        log.info("recorder: %s -> %s", ", ".join(self.key_exprs), self.options.output)

    def _ask_desired(self) -> None:
        self._query_desired()
        while not self.tracker_seen.wait(0.5) and not self.stop.is_set():
            pass
        if not self.desired_seen and not self.stop.is_set():
            self._query_desired()

    def _query_desired(self) -> None:
        for key, data in self.query(self.keys.desired, 2.0):
            if self._on_message(key, data, time.time_ns()):
                self.counters.inc("desired_by_query")
        for key, data in self.query(self.keys.params("*"), 2.0):  # nodes started before
            self._on_message(key, data, time.time_ns())

    def status(self) -> dict:
        wall = time.monotonic() - self.t_start
        return {
            "output": self.options.output,
            **(self.out.status(wall) if self.out is not None else {}),
            **process_usage(wall),
            **(self.options.images or ImagePolicy()).status(),
            "files": [str(p) for p in getattr(self.rec, "paths", [self.options.output])],
        }

    def record(self) -> dict:
        if self._closed.is_set() and self.out is not None:  # exiting, unsubscribed: the
            self.out.finish()  # file first, so that the counters file has the final account
        return super().record()

    def __exit__(self, *exc) -> None:
        # unsubscribed, the publishers' counts at the end (what they put after the last one
        # received is missed, not counted twice), then the base class (record() closes the
        # file; at_exit, whatever failed)
        try:
            if self.lives is not None:
                self.lives.finish(self.subs)
        finally:
            super().__exit__(*exc)


def open_output(o: RecorderOptions) -> McapRecorder | SplitRecorder:
    """The file, or the split set, a recorder writes."""
    split_s, split_bytes = o.split_duration_s, int(o.split_mb * 1e6) if o.split_mb else None
    if split_s or split_bytes:
        return SplitRecorder(
            o.output, split_s, o.compression, split_bytes=split_bytes, images=o.images
        )
    return McapRecorder(o.output, o.compression, images=o.images)


class PublisherLives:
    """The recorded robot's publishers (``PUBLISHERS``), each process (life) told apart by
    pid, for ``missed`` (:class:`episervo.recording.loss.Missed`): their counts before the
    recorder subscribes (what they put before is no loss); each life begun since, by its
    pid, as its liveliness token appears (a watch declared before those counts, so none is
    missed), with the count of the life before it if that one wrote its counters file (the
    launcher restarts a child once it has exited); at the end, once the recorder no longer
    receives, the counters files written since ``since`` (epoch s; a launch stops its
    publishers before its recorder) and the live statuses. A life whose pid or count cannot
    be learnt (killed) leaves its key's published count unknown, said as such."""

    def __init__(self, node: RecorderNode, missed: Missed, since: float):
        self.node, self.missed, self.since = node, missed, since
        self.names = sorted({name for name, _ in PUBLISHERS.values()})
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._worker: threading.Thread | None = None

    def start(self) -> None:
        self.node.watch_alive("*", self._on_token)
        for name in self.names:
            rec = _status(self.node, name)
            if rec is not None:
                self._apply(name, rec, "before")
            elif name in self.node.alive(name, timeout=1.0):
                self._not_known(name, f"{name} ran at the recorder's start, its count unknown")
        self._worker = self.node._thread(self._work, "publisher-lives")

    def finish(self, subs) -> None:
        """The counts at the end, once ``subs`` (the recorder's subscriptions) are gone."""
        for sub in subs:
            try:
                sub.undeclare()
            except Exception:  # a session already closing: gone with it
                pass
        if self._worker is not None:
            self._events.put(None)
            self._worker.join(10.0)
        for name in self.names:
            self._from_file(name)
            rec = _status(self.node, name)
            if rec is not None:
                self._apply(name, rec, "end")
        with self.node.counters.lock:
            self.missed.end_counted()

    def _on_token(self, name: str, alive: bool) -> None:
        self._events.put((name, alive))  # queries wait: not on Zenoh's thread

    def _work(self) -> None:
        while (event := self._events.get()) is not None:
            name, alive = event
            if alive:  # its parameters, should its own announcement miss this recorder's
                self._ask_params(name)  # route (a loaded machine): the same bytes again
            if name not in self.names:
                continue
            self._from_file(name)  # the life that went, if it wrote its counters
            if alive:
                rec = _status(self.node, name, 2.0)
                if rec is None:
                    self._not_known(name, f"a {name} started and did not tell its pid")
                else:
                    self._apply(name, rec, "began")

    def _ask_params(self, name: str) -> None:
        node = self.node
        for key, data in node.query(node.keys.params(name), 2.0):
            if node._on_message(key, data, time.time_ns()):
                node.counters.inc("params_by_query")

    def _from_file(self, name: str) -> None:
        run_dir = self.node.opt.run_dir
        if not run_dir:
            return
        try:
            fresh = counters_path(run_dir, name).stat().st_mtime >= self.since
        except OSError:
            return
        rec = read_counters(run_dir, name) if fresh else None
        if rec is not None:
            self._apply(name, rec, "end")

    def _apply(self, name: str, rec: dict, what: str) -> None:
        """A record (status or counters file) of life ``rec["pid"]`` of ``name``: its count
        ``before`` the recording, a life that ``began`` since, or its count at its ``end``."""
        pid, counts = rec.get("pid"), rec.get("counters")
        if not isinstance(pid, int) or not isinstance(counts, dict):
            self._not_known(name, f"{name}'s status names no pid and counters")
            return
        with self.node.counters.lock:
            for tail, (who, counter) in PUBLISHERS.items():
                key, n = f"{self.node.keys.root}/{tail}", counts.get(counter, 0)
                if who != name or not isinstance(n, int):
                    continue
                if what == "before":
                    self.missed.began(key, pid, n)
                elif what == "began":
                    self.missed.began(key, pid)
                else:
                    self.missed.ended(key, pid, n)

    def _not_known(self, name: str, why: str) -> None:
        with self.node.counters.lock:
            for tail, (who, _) in PUBLISHERS.items():
                if who == name:
                    self.missed.not_known(f"{self.node.keys.root}/{tail}", why)


def _status(node: Node, name: str, timeout: float = 1.0) -> dict | None:
    """``name``'s live status (a query that nobody serves ends at once)."""
    for _, data in node.query(node.keys.status(name), timeout):
        try:
            return json.loads(data)
        except ValueError:
            continue
    return None


def _positive_seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (v > 0 and v != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return v


def parser() -> argparse.ArgumentParser:
    p = node_parser("episervo-record", "Record episervo messages to MCAP.")
    p.add_argument("-o", "--output", default="session.mcap")
    p.add_argument(
        "--keys",
        nargs="*",
        default=None,
        metavar="KEYEXPR",
        help="key expressions (default: everything under the robot namespace)",
    )
    p.add_argument(
        "--split-duration",
        type=_positive_seconds,
        default=None,
        metavar="S",
        help="start a new file every S seconds (FILE.mcap, then FILE_001.mcap, ...)",
    )
    p.add_argument(
        "--split-size",
        type=positive_arg,
        default=None,
        metavar="MB",
        help="start a new file once one holds MB megabytes",
    )
    p.add_argument(
        "--images",
        choices=IMAGE_FORMATS,
        default="raw",
        help="camera images as on the wire (raw: zstd chunks keep them lossless), png "
        "(lossless, about as small as raw and zstd, twice the CPU), jpeg, or h264 (each "
        "camera one video stream, about a tenth of JPEG's size; lossy)",
    )
    p.add_argument(
        "--h264-crf",
        type=int,
        default=28,
        metavar="CRF",
        help="H.264 quality, 0-51, lower is better and larger (default 28: about 4.5 KB and "
        "32 dB PSNR a 640 x 640 frame of the paper run)",
    )
    p.add_argument("--jpeg-quality", type=int, default=80, metavar="Q", help="1-100")
    p.add_argument(
        "--image-rate",
        type=positive_arg,
        default=None,
        metavar="HZ",
        help="keep at most HZ camera images a second (every other message is kept)",
    )
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    p.add_argument(
        "--max-queue-mb",
        type=positive_arg,
        default=MAX_QUEUE_BYTES / 1e6,
        metavar="MB",
        help="the most received and not yet written (a slow disk's backlog); a message past "
        "it is dropped and counted (queue_full) (default %(default)g)",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument(
        "--name",
        default="recorder",
        help="node name (token, status key); give a second recorder another one",
    )
    return p


def _image_policy(a) -> ImagePolicy | None:
    if a.images == "raw" and a.image_rate is None:
        return None
    try:
        return ImagePolicy(a.images, a.jpeg_quality, a.image_rate, crf=a.h264_crf)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def options(a) -> RecorderOptions:
    """The recorder's options from its parsed command line."""
    return RecorderOptions(
        output=a.output,
        keys=tuple(a.keys or ()),
        split_duration_s=a.split_duration,
        split_mb=a.split_size,
        images=_image_policy(a),
        compression=a.compression,
        name=a.name,
        force=a.force,
        max_queue_bytes=int(a.max_queue_mb * 1e6),
    )


def entry_with(p: argparse.ArgumentParser, argv=None) -> int:
    def make(a, opt, stop) -> RecorderNode:
        return RecorderNode(opt, stop, options(a))

    return run_node(make, p, argv, grace_s=RECORDER_GRACE_S)


def entry(argv=None) -> int:
    return entry_with(parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
