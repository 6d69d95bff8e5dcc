"""Per-node event counters: served on the status queryable, written to a file at exit."""

from __future__ import annotations

import json
import logging
import threading
from pathlib import Path

from .files import write_atomic

log = logging.getLogger("episervo")


class Counters:
    """Thread-safe named counts."""

    def __init__(self) -> None:
        self.values: dict[str, int] = {}
        self.lock = threading.Lock()

    def inc(self, name: str, n: int = 1) -> int:
        with self.lock:
            v = self.values[name] = self.values.get(name, 0) + n
            return v

    def get(self, name: str) -> int:
        with self.lock:
            return self.values.get(name, 0)

    def snapshot(self) -> dict[str, int]:
        with self.lock:
            return dict(self.values)

    def warn(self, who: str, counter: str, fmt: str, *args) -> None:
        """Count an event and log it: the first five, then every 1000th (a flood of bad input
        must not flood the log)."""
        n = self.inc(counter)
        if n <= 5 or n % 1000 == 0:
            log.warning("%s: " + fmt + " (%s #%d)", who, *args, counter, n)


def counters_path(run_dir: str | Path, name: str) -> Path:
    return Path(run_dir) / f"{name}.counters.json"


def write_counters(run_dir: str | Path, name: str, record: dict) -> Path:
    """Write ``record`` to ``run_dir/<name>.counters.json`` atomically (a reader never sees
    half a file)."""
    p = counters_path(run_dir, name)
    write_atomic(p, json.dumps(record, indent=1, default=float) + "\n")
    return p


def read_counters(run_dir: str | Path, name: str) -> dict | None:
    """The record a node wrote at exit, or None if it wrote none (it never ran, or was
    killed)."""
    try:
        return json.loads(counters_path(run_dir, name).read_text())
    except (OSError, ValueError):
        return None
