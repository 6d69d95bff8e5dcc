"""What is on the wire, for people: ``episervo topics``, ``echo`` and ``hz``.

Tool nodes (no liveliness token) that subscribe raw and decode only what they show. Rates
come from the receive times of the messages themselves (:class:`KeyRate`), so they hold
whatever the clock of the publishing host says.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from episervo.errors import InputError
from episervo.messages import Message, MessageError, decode_any, peek_schema
from episervo.runtime import Node, ZenohOptions, as_tool
from episervo.suggest import close_matches


def full_key(robot: str, key: str) -> str:
    """``base/odom`` -> ``episervo/<robot>/base/odom``; a key that starts with ``episervo/``
    is taken as it is (another robot's, or a wildcard)."""
    key = key.strip().strip("/")
    if not key:
        raise InputError("KEY", "a key such as base/odom", "an empty one")
    return key if key.startswith("episervo/") else f"episervo/{robot}/{key}"


@dataclass
class KeyRate:
    """Receive times (seconds) and sizes of one key's messages, the last ``window`` kept."""

    window: int = 300
    schema: str = ""
    count: int = 0
    nbytes: int = 0
    times: list[float] = field(default_factory=list)

    def add(self, t: float, size: int) -> None:
        self.count += 1
        self.nbytes += size
        self.times.append(t)
        if len(self.times) > self.window:
            del self.times[: len(self.times) - self.window]

    def stats(self) -> dict:
        """rate_hz over the window (None below two messages), and the intervals' mean, min,
        max and standard deviation in ms."""
        t = np.asarray(self.times)
        out: dict = {"count": self.count, "bytes": self.nbytes, "schema": self.schema}
        if len(t) < 2 or t[-1] <= t[0]:
            return {**out, "rate_hz": None}
        d = np.diff(t) * 1e3
        return {
            **out,
            "rate_hz": (len(t) - 1) / (t[-1] - t[0]),
            "interval_ms": {
                "mean": float(d.mean()),
                "min": float(d.min()),
                "max": float(d.max()),
                "std": float(d.std()),
            },
            "window": len(t),
        }


def topics(opt: ZenohOptions, duration_s: float = 2.0, robot: str | None = None) -> dict:
    """Every key that published within ``duration_s``: {key: KeyRate.stats() plus
    bytes_per_s}. robot: the namespace (default the options' robot; "*" for every robot)."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError("duration", "a finite number > 0 (s)", duration_s)
    rates: dict[str, KeyRate] = {}
    lock = threading.Lock()

    def on_sample(key: str, payload: bytes, t_ns: int) -> None:
        with lock:
            r = rates.get(key)
            if r is None:
                r = rates[key] = KeyRate()
                try:
                    r.schema = peek_schema(payload)[0]
                except MessageError:
                    r.schema = "(not an episervo message)"
            r.add(t_ns / 1e9, len(payload))

    with Node("topics", as_tool(opt, duration_s), liveliness=False) as node:
        node.subscribe_bytes(f"episervo/{robot or opt.robot}/**", on_sample)
        node.wait_router(min(2.0, duration_s))
        node.stop.wait(duration_s)
    with lock:
        out = {}
        for k, r in sorted(rates.items()):
            st = r.stats()
            st["bytes_per_s"] = r.nbytes / duration_s
            out[k] = st
        return out


def readable(msg: Message) -> dict:
    """A message's fields for a person: bytes as their length, arrays as their shape and
    dtype with the first rows."""
    out: dict = {"schema": f"{msg.SCHEMA} v{msg.VERSION}"}
    for f in msg.FIELDS:
        v = getattr(msg, f.name)
        if isinstance(v, (bytes, bytearray, memoryview)):
            v = f"<{len(v)} bytes>"
        elif isinstance(v, np.ndarray):
            head = np.array2string(v[:3], precision=4, separator=", ", threshold=12)
            v = f"array {tuple(v.shape)} {v.dtype}" + (f" {head}" if v.size else "")
            if len(v) and v.count("\n"):
                v = " ".join(v.split())
        out[f.name] = v
    return out


def echo(
    opt: ZenohOptions,
    key: str,
    count: int | None = None,
    timeout: float | None = None,
    on_message=None,
    stop: threading.Event | None = None,
    first_within: float | None = None,
) -> int:
    """Decode the messages on ``key`` and hand each to ``on_message(key, msg or error)`` until
    ``count`` arrived, ``timeout`` passed, ``stop`` is set, or no message came within
    ``first_within`` seconds (None: no limit); returns how many arrived. An exception of
    ``on_message`` (stdout closed) ends the echo and is raised here."""
    k = full_key(opt.robot, key)
    done = stop or threading.Event()
    n = [0]
    failed: list[BaseException] = []
    lock = threading.Lock()

    def on_sample(skey: str, payload: bytes, t_ns: int) -> None:
        with lock:
            if done.is_set():
                return
            try:
                m: Message | str = decode_any(payload)
            except MessageError as exc:
                m = f"undecodable ({len(payload)} bytes): {exc}"
            n[0] += 1
            try:
                if on_message is not None:
                    on_message(skey, m)
            except Exception as exc:  # raised in the caller's thread, not Zenoh's
                failed.append(exc)
                done.set()
            if count is not None and n[0] >= count:
                done.set()

    with Node("echo", as_tool(opt, first_within or timeout), liveliness=False) as node:
        node.subscribe_bytes(k, on_sample)
        for _ in _ticks(done, node.stop, timeout, 0.2, first_within, lambda: n[0]):
            pass
        done.set()
    if failed:
        raise failed[0]
    return n[0]


def _ticks(
    stop: threading.Event,
    node_stop: threading.Event,
    duration: float | None,
    period,
    first_within: float | None = None,
    arrived=lambda: 1,
):
    """Yield every ``period`` s until ``stop`` or ``node_stop`` is set, ``duration`` passed
    (None: no limit), or ``arrived()`` is still 0 ``first_within`` s after the start (None:
    no limit); each wait ends early when ``stop`` is set."""
    t0 = time.monotonic()
    ends = [t0 + d for d in (duration,) if d is not None]
    while not stop.is_set() and not node_stop.is_set():
        now = time.monotonic()
        end = min(
            ends + ([t0 + first_within] if first_within and not arrived() else []), default=None
        )
        left = None if end is None else end - now
        if left is not None and left <= 0:
            return
        stop.wait(period if left is None else min(period, left))
        yield


def missing_key_hint(opt: ZenohOptions, key: str, listen_s: float = 1.0) -> str:
    """What to say when nothing arrived on ``key``: the live keys close to it ("did you mean
    base/odom?"), else the live keys of the robot, else that nothing is published. Listens
    ``listen_s`` seconds (:func:`topics`). Keys are shown as they were asked: relative to the
    robot (``base/odom``) unless asked in full."""
    k = full_key(opt.robot, key)
    relative = not key.strip().strip("/").startswith("episervo/")
    robot = opt.robot if relative else (k.split("/")[1] if k.count("/") >= 2 else "*")
    prefix = f"episervo/{opt.robot}/"
    live = [
        lk[len(prefix) :] if relative and lk.startswith(prefix) else lk
        for lk in topics(opt, listen_s, robot)
    ]
    asked = k[len(prefix) :] if relative and k.startswith(prefix) else k
    if not live:
        return (
            f"nothing is published under episervo/{robot}/ (is the robot running? episervo status)"
        )
    near = close_matches(asked, live)
    if near:
        return f"did you mean {' or '.join(near)}?"
    shown = ", ".join(live[:8]) + (f" and {len(live) - 8} more" if len(live) > 8 else "")
    return f"live keys: {shown}"


def hz(
    opt: ZenohOptions,
    key: str,
    window: int = 300,
    period_s: float = 1.0,
    duration_s: float | None = None,
    on_stats=None,
    stop: threading.Event | None = None,
    first_within: float | None = None,
) -> dict:
    """Measure the rate of ``key``: ``on_stats(stats)`` every ``period_s``, until
    ``duration_s`` passed, ``stop`` is set, or no message came within ``first_within``
    seconds (None: no limit); returns the last stats."""
    k = full_key(opt.robot, key)
    rate = KeyRate(window=window)
    lock = threading.Lock()
    stop = stop or threading.Event()

    def on_sample(skey: str, payload: bytes, t_ns: int) -> None:
        with lock:
            rate.add(t_ns / 1e9, len(payload))

    with Node("hz", as_tool(opt, first_within or duration_s), liveliness=False) as node:
        node.subscribe_bytes(k, on_sample)
        for _ in _ticks(stop, node.stop, duration_s, period_s, first_within, lambda: rate.count):
            if on_stats is not None:
                with lock:
                    on_stats(rate.stats())
    with lock:
        return rate.stats()
