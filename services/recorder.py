"""Recorder node: subscribe under the robot namespace and write every message to MCAP as it
was on the wire (see episervo.recording). Callbacks only enqueue; a writer thread compresses
and writes (episervo.recording_queue), so a slow disk never stalls Zenoh delivery; every
message on a numbered key that is published and not recorded is counted, by why
(episervo.recording_loss)."""

from __future__ import annotations

import argparse
import json
import logging
import resource
import threading
import time

from episervo.cli.args import positive_arg
from episervo.errors import ConfigError, MessageError, RouterUnreachable
from episervo.messages import decode_any
from episervo.recording import (
    IMAGE_FORMATS,
    ImagePolicy,
    McapRecorder,
    SplitRecorder,
    split_name,
)
from episervo.recording_loss import PUBLISHERS
from episervo.recording_queue import MAX_QUEUE_BYTES, WriteQueue
from episervo.runtime import Node, node_parser, run_node
from episervo.runtime.counters import counters_path, read_counters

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


class RecorderNode(Node):
    def __init__(
        self,
        opt,
        stop=None,
        *,
        output: str = "session.mcap",
        keys: tuple[str, ...] = (),
        split_duration_s: float | None = None,
        split_mb: float | None = None,
        images: ImagePolicy | None = None,
        compression: str = "zstd",
        name: str = "recorder",
        force: bool = False,
        router_timeout_s: float = 10.0,
        max_queue_bytes: int = MAX_QUEUE_BYTES,
    ):
        super().__init__(name, opt, stop)
        self.output, self.compression, self.split = output, compression, split_duration_s
        self.split_bytes = int(split_mb * 1e6) if split_mb else None
        self.images = images
        check_output(output, force)
        self.router_timeout_s = router_timeout_s
        self.key_exprs = keys or (f"{self.keys.root}/**",)
        self.max_queue_bytes = max_queue_bytes
        self.t_start, self.t_wall_start = time.monotonic(), time.time()
        self.out: WriteQueue | None = None
        self.desired_seen: set[int] = set()
        self.tracker_seen = threading.Event()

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
        if not self.wait_router(self.router_timeout_s):
            raise RouterUnreachable(
                self.opt.connect, f"no router within {self.router_timeout_s:g} s"
            )
        self.rec = open_output(
            self.output, self.split, self.split_bytes, self.compression, self.images
        )
        self.out = WriteQueue(self.rec, self.counters.lock, self.warn_counted, self.max_queue_bytes)
        self.out.start()
        for k in self.key_exprs:
            self.subscribe_bytes(k, self._on_message)
        self._count_published(before=True)  # before the token: before a launch starts them
        if self.key_exprs == (f"{self.keys.root}/**",):
            # the desired image is published once, and a new subscriber's route can miss it:
            # a recorder asks for it at start and again at the tracker's first frame
            self._thread(self._ask_desired, "ask-desired")
        log.info("recorder: %s -> %s", ", ".join(self.key_exprs), self.output)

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
        ru = resource.getrusage(resource.RUSAGE_SELF)
        wall = time.monotonic() - self.t_start
        cpu = ru.ru_utime + ru.ru_stime
        return {
            "output": self.output,
            **(self.out.status(wall) if self.out is not None else {}),
            "wall_s": round(wall, 3),
            "cpu_s": round(cpu, 3),
            "cpu_share": round(cpu / wall, 4) if wall > 0 else None,
            **(self.images or ImagePolicy()).status(),
            "files": [str(p) for p in getattr(self.rec, "paths", [self.output])],
        }

    def _count_published(self, before: bool) -> None:
        """Each publisher's count, at the start (one running already) or the end; only when
        recording all of the robot (with --keys: seq gaps alone)."""
        if self.out is None or self.key_exprs != (f"{self.keys.root}/**",):
            return
        counts = publisher_counts(self, None if before else self.t_wall_start)
        with self.counters.lock:
            (self.out.missed.before if before else self.out.missed.final).update(counts)

    def record(self) -> dict:
        if self._closed.is_set() and self.out is not None:  # exiting, unsubscribed: the
            self.out.finish()  # file first, so that the counters file has the final account
        return super().record()

    def __exit__(self, *exc) -> None:
        # the publishers' counts while we still listen, then unsubscribe (the base class:
        # record() then closes the file), and the file is closed whatever failed
        try:
            self._count_published(before=False)
            super().__exit__(*exc)
        finally:
            if self.out is not None:
                self.out.finish()


def open_output(
    output: str,
    split_s: float | None,
    split_bytes: int | None,
    compression: str,
    images: ImagePolicy | None,
) -> McapRecorder | SplitRecorder:
    """The file, or the split set, a recorder writes."""
    if split_s or split_bytes:
        return SplitRecorder(output, split_s, compression, split_bytes=split_bytes, images=images)
    return McapRecorder(output, compression, images=images)


def publisher_counts(node: Node, since: float | None) -> dict[str, int]:
    """By numbered key of ``node``'s robot: the count its publisher put (``PUBLISHERS``),
    from its counters file in the run folder when written since ``since`` (epoch s: a
    launch stops its publishers before its recorder), else from its live status (a query
    that nobody serves ends at once)."""
    out, records = {}, {}
    for tail, (name, counter) in PUBLISHERS.items():
        if name not in records:
            records[name] = _publisher_record(node, name, since)
        n = (records[name] or {}).get("counters", {}).get(counter)
        if isinstance(n, int):
            out[f"{node.keys.root}/{tail}"] = n
    return out


def _publisher_record(node: Node, name: str, since: float | None) -> dict | None:
    if since is not None and node.opt.run_dir:
        try:
            if counters_path(node.opt.run_dir, name).stat().st_mtime >= since:
                return read_counters(node.opt.run_dir, name)
        except OSError:
            pass
    for _, data in node.query(node.keys.status(name), 1.0):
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


def entry_with(p: argparse.ArgumentParser, argv=None) -> int:
    return run_node(
        lambda a, opt, stop: RecorderNode(
            opt,
            stop,
            output=a.output,
            keys=tuple(a.keys or ()),
            split_duration_s=a.split_duration,
            split_mb=a.split_size,
            images=_image_policy(a),
            compression=a.compression,
            name=a.name,
            force=a.force,
            max_queue_bytes=int(a.max_queue_mb * 1e6),
        ),
        p,
        argv,
        grace_s=RECORDER_GRACE_S,
    )


def entry(argv=None) -> int:
    return entry_with(parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
