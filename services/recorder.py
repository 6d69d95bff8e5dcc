"""Recorder: subscribe under the robot namespace and write every message to MCAP as it was
on the wire (see episervo.recording). Callbacks only enqueue; a writer thread compresses and
writes, so a slow disk never stalls Zenoh delivery and nothing is dropped."""

from __future__ import annotations

import argparse
import json
import queue
import threading
import time
from dataclasses import dataclass

import zenoh

from episervo.recording import McapRecorder, SplitRecorder
from episervo.transport import Keys, ZenohOptions, base_parser, log, run_entry, zenoh_config


@dataclass(frozen=True)
class RecorderConfig:
    output: str = "session.mcap"
    keys: tuple[str, ...] = ()
    split_duration_s: float | None = None
    compression: str = "zstd"


def main(cfg: RecorderConfig, opt: ZenohOptions, stop: threading.Event | None = None) -> int:
    stop = stop or threading.Event()
    keys = cfg.keys or (f"{Keys(opt.robot).root}/**",)
    q: queue.SimpleQueue = queue.SimpleQueue()
    rec = (SplitRecorder(cfg.output, cfg.split_duration_s, cfg.compression)
           if cfg.split_duration_s else McapRecorder(cfg.output, cfg.compression))
    stats = {"received": 0, "bytes": 0}
    t_start = time.monotonic()

    def writer() -> None:
        while True:
            item = q.get()
            if item is None:
                break
            rec.write(*item)
        rec.close()

    th = threading.Thread(target=writer, name="mcap-writer", daemon=True)
    th.start()
    with zenoh.open(zenoh_config(opt)) as session:
        def cb(sample) -> None:
            t = time.time_ns()                  # the receive time, before copying the payload
            data = sample.payload.to_bytes()
            stats["received"] += 1
            stats["bytes"] += len(data)
            q.put((str(sample.key_expr), data, t))

        subs = [session.declare_subscriber(k, cb) for k in keys]
        token = session.liveliness().declare_token(f"{Keys(opt.robot).alive}/recorder")
        log.info("recorder: %s -> %s", ", ".join(keys), cfg.output)
        try:
            stop.wait()
        finally:
            token.undeclare()
            for s in subs:
                s.undeclare()
    q.put(None)
    th.join()
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    wall = time.monotonic() - t_start
    cpu = ru.ru_utime + ru.ru_stime
    log.info("recorder final counters %s", json.dumps({
        "received": stats["received"], "bytes": stats["bytes"], "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3), "cpu_share": round(cpu / wall, 4) if wall > 0 else None,
        "write_rate_MBps": round(stats["bytes"] / wall / 1e6, 3) if wall > 0 else None}))
    return 0


def build(args: argparse.Namespace) -> RecorderConfig:
    return RecorderConfig(output=args.output, keys=tuple(args.keys or ()),
                          split_duration_s=args.split_duration, compression=args.compression)


def _positive_seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (v > 0 and v != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return v


def parser() -> argparse.ArgumentParser:
    p = base_parser("episervo-record", "Record episervo messages to MCAP.")
    p.add_argument("-o", "--output", default="session.mcap")
    p.add_argument("--keys", nargs="*", default=None, metavar="KEYEXPR",
                   help="key expressions (default: everything under the robot namespace)")
    p.add_argument("--split-duration", type=_positive_seconds, default=None, metavar="S",
                   help="start a new file every S seconds (FILE_000.mcap, FILE_001.mcap, ...)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    return p


def entry(argv=None) -> int:
    return run_entry(main, build, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
