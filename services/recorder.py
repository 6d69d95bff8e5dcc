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
from pathlib import Path

import zenoh

from episervo.recording import McapRecorder
from episervo.transport import Keys, ZenohOptions, base_parser, log, run_entry, zenoh_config


@dataclass(frozen=True)
class RecorderConfig:
    output: str = "session.mcap"
    keys: tuple[str, ...] = ()
    split_duration_s: float | None = None
    compression: str = "zstd"


def _split_name(base: Path, i: int) -> Path:
    return base.with_name(f"{base.stem}_{i:03d}{base.suffix or '.mcap'}")


def main(cfg: RecorderConfig, opt: ZenohOptions, stop: threading.Event | None = None) -> int:
    stop = stop or threading.Event()
    keys = cfg.keys or (f"{Keys(opt.robot).root}/**",)
    q: queue.SimpleQueue = queue.SimpleQueue()
    base = Path(cfg.output)
    part = 0
    rec = McapRecorder(_split_name(base, 0) if cfg.split_duration_s else base, cfg.compression)
    started = time.monotonic()
    stats = {"received": 0, "bytes": 0}
    t_start = time.monotonic()

    def writer() -> None:
        nonlocal rec, part, started
        while True:
            item = q.get()
            if item is None:
                break
            if cfg.split_duration_s and time.monotonic() - started > cfg.split_duration_s:
                rec.close()
                part += 1
                rec = McapRecorder(_split_name(base, part), cfg.compression)
                started = time.monotonic()
            rec.write(*item)
        rec.close()

    th = threading.Thread(target=writer, name="mcap-writer", daemon=True)
    th.start()
    with zenoh.open(zenoh_config(opt)) as session:
        def cb(sample) -> None:
            data = sample.payload.to_bytes()
            stats["received"] += 1
            stats["bytes"] += len(data)
            q.put((str(sample.key_expr), data, time.time_ns()))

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


def parser() -> argparse.ArgumentParser:
    p = base_parser("episervo-record", "Record episervo messages to MCAP.")
    p.add_argument("-o", "--output", default="session.mcap")
    p.add_argument("--keys", nargs="*", default=None, metavar="KEYEXPR",
                   help="key expressions (default: everything under the robot namespace)")
    p.add_argument("--split-duration", type=float, default=None, metavar="S",
                   help="start a new file every S seconds (FILE_000.mcap, FILE_001.mcap, ...)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    return p


def entry(argv=None) -> int:
    return run_entry(main, build, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
