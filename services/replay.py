"""Replay a recording: republish every message on its key with the original timing.

``rate`` scales time (2 = twice as fast); ``rate=0`` publishes as fast as the transport
takes it, with blocking congestion control so nothing is dropped. Timing: a coarse sleep
then a short spin to the target instant of each message, so gaps are reproduced to well
under a millisecond on an idle machine.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Callable

import zenoh

from episervo.errors import EpiservoError
from episervo.recording import read_recording
from episervo.runtime import Keys, Node, ZenohOptions, as_tool


def select(messages, keys: tuple[str, ...] = (), start_offset_s: float = 0.0):
    """Messages (sorted by log time) whose key matches one of ``keys`` (key expressions; all
    when empty), from ``start_offset_s`` seconds after the first one."""
    msgs = sorted(messages, key=lambda m: m[2])
    if not msgs:
        return []
    if keys:
        kes = [zenoh.KeyExpr(k) for k in keys]
        msgs = [m for m in msgs if any(ke.intersects(zenoh.KeyExpr(m[0])) for ke in kes)]
    t0 = msgs[0][2] if msgs else 0
    return [m for m in msgs if m[2] - t0 >= start_offset_s * 1e9]


#: key tails that command the robot: a replay withholds them unless told otherwise
COMMAND_TAILS = ("base/cmd_vel", "base/estop", "tracker/teach", "tracker/desired/set")


def is_command_key(key: str) -> bool:
    """base/cmd_vel, tracker/teach, tracker/desired/set (a route node's key images: they
    change the goal), and anything under base/estop (engage, release, and the single key of
    recordings made before they were split)."""
    return any(key.endswith("/" + t) or f"/{t}/" in key for t in COMMAND_TAILS)


class ReplayRefused(EpiservoError):
    """A replay that could move a live robot."""


def _remapped(k: str, remap: tuple[tuple[str, str], ...]) -> str:
    for a, b in remap:
        if k.startswith(a):
            return b + k[len(a) :]
    return k


def _live_bases(node: Node, robot: str) -> list[str]:
    """Names of live nodes of ``robot`` that are bases (their status says they are)."""
    import json

    keys = Keys(robot)
    out = []
    names = {k.rsplit("/", 1)[-1] for k, _ in node.liveliness_query(keys.token("*"), 1.0)}
    for name in sorted(names):
        for _, data in node.query(keys.status(name), 1.0):
            try:
                if "safety" in json.loads(data):
                    out.append(name)
            except ValueError:
                pass
    return out


def _wait_until(target: float, stop: threading.Event) -> None:
    while True:
        dt = target - time.perf_counter()
        if dt <= 0:
            return
        if dt > 0.002:
            stop.wait(dt - 0.0015)
        # the last 1.5 ms: spin for precision


def replay(
    path: str | Path | Sequence[str | Path],
    opt: ZenohOptions,
    rate: float = 1.0,
    loop: bool = False,
    keys: tuple[str, ...] = (),
    start_offset_s: float = 0.0,
    remap: tuple[tuple[str, str], ...] = (),
    stop: threading.Event | None = None,
    progress: Callable[[int, int], None] | None = None,
    match_timeout_s: float = 2.0,
    allow_commands: bool = False,
    force: bool = False,
) -> dict:
    """Publish the recording; returns counts per key (``withheld``: the command messages not
    published) and whether it was truncated.

    Command keys (``base/cmd_vel``, ``base/estop``, ``tracker/teach``) are withheld unless
    ``allow_commands``; with it, the replay refuses (ReplayRefused) while a live base answers
    on a robot it would command, unless ``force``."""
    stop = stop or threading.Event()
    rec = read_recording(path)
    msgs = select(rec.messages, keys, start_offset_s)
    withheld = sum(1 for m in msgs if is_command_key(m[0]))
    if not allow_commands:
        msgs = [m for m in msgs if not is_command_key(m[0])]
    counts: dict[str, int] = {}
    passes = 0
    with Node("replay", as_tool(opt), stop, liveliness=False) as node:
        if allow_commands and not force:
            robots = {
                k.split("/")[1]
                for k in (_remapped(m[0], remap) for m in msgs)
                if is_command_key(k) and k.startswith("episervo/")
            }
            node.wait_router(2.0)
            for robot in sorted(robots):
                live = _live_bases(node, robot)
                if live:
                    raise ReplayRefused(
                        f"robot {robot!r} has a live base ({', '.join(live)}): replaying its "
                        "commands would move it; add --force to do it anyway"
                    )
        pubs = {k: node.publisher(_remapped(k, remap), block=True) for k in {m[0] for m in msgs}}
        # a new session learns the subscribers within milliseconds; publishing before that
        # would lose the first messages, so wait (bounded) until every key has one
        node.wait_matched(list(pubs.values()), match_timeout_s)
        while not stop.is_set() and msgs:
            t_wall0, t_log0 = time.perf_counter(), msgs[0][2]
            for i, (key, _, t_log, _, data) in enumerate(msgs):
                if stop.is_set():
                    break
                if rate > 0:
                    _wait_until(t_wall0 + (t_log - t_log0) / 1e9 / rate, stop)
                pubs[key].put_bytes(data)
                counts[key] = counts.get(key, 0) + 1
                if progress and (i % 200 == 0 or i == len(msgs) - 1):
                    progress(i + 1, len(msgs))
            passes += 1
            if not loop:
                break
    return {
        "withheld_commands": 0 if allow_commands else withheld,
        "counts": counts,
        "messages": sum(counts.values()),
        "passes": passes,
        "complete_file": rec.complete,
        "truncated": rec.truncated_reason,
    }
