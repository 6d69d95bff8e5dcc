"""``episervo teleop``: drive the base by hand from a terminal, with the teleop role.

Its Twists go on ``base/teleop``, which the base takes before the controller's while they
flow (:mod:`episervo.drivers.safety`). It publishes at ``rate_hz`` while a key is held,
then zero a few times when the keys are released (the robot stops at once, not at its
deadman), then nothing, so that a controller may drive again. It stops the robot when a
key is released, when the terminal loses focus, and at exit whatever ends it (``x``, Esc,
Ctrl-C, SIGTERM, a closed terminal). The terminal is in raw mode while it runs, and as it was
after. The keys are :mod:`episervo.teleop`'s."""

from __future__ import annotations

import os
import select
import sys
import termios
import threading
import time
import tty
from typing import TextIO

from episervo.errors import ConfigError
from episervo.messages import OdometryMsg, TwistMsg
from episervo.runtime import Node, ZenohOptions, as_tool, zenoh_config
from episervo.teleop import DISABLE, ENABLE, HeldKeys, decode

#: zeros published after the keys are released (at the rate: 0.15 s at 20 Hz)
ZEROS_AFTER = 3
HELP = (
    "teleop: w/s forward/back, a/d left/right, q/e turn (arrows: forward/back, turn); "
    "space stops, +/- speed, x or Esc ends. Release the keys and the robot stops."
)


def teleop(
    opt: ZenohOptions,
    keys: HeldKeys,
    rate_hz: float = 20.0,
    stdin: TextIO | None = None,
    out: TextIO | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Run until ended; returns the exit status. stdin must be a terminal."""
    stdin, out = stdin or sys.stdin, out or sys.stdout
    zenoh_config(as_tool(opt))  # a bad configuration file is said first, as by every tool
    if not stdin.isatty():
        raise ConfigError(
            "episervo teleop needs a terminal (stdin is not one); to drive from a script, "
            f"publish episervo.Twist on episervo/{opt.robot}/base/teleop with the teleop "
            "role's config (docs/security.md)"
        )
    fd = stdin.fileno()
    saved = termios.tcgetattr(fd)
    stop = stop or threading.Event()
    odom: list[OdometryMsg] = []
    with Node("teleop", as_tool(opt), liveliness=False) as node:
        pub = node.publisher(node.keys.teleop)

        def on_odom(m: OdometryMsg) -> None:
            odom[:] = [m]  # the newest only: what the status line shows

        node.subscribe(node.keys.odom, OdometryMsg, on_odom)
        seq = 0

        def send(vx: float, vy: float, omega: float) -> None:
            nonlocal seq
            pub.put(TwistMsg(time.time(), seq, vx, vy, omega))
            seq += 1

        try:
            tty.setraw(fd)  # keys one by one, no echo; Ctrl-C is a byte (decode's quit)
            out.write(ENABLE + HELP + "\r\n")
            out.flush()
            pending, zeros, period = b"", 0, 1.0 / rate_hz
            due = time.monotonic()
            while not stop.is_set():
                ready, _, _ = select.select([fd], [], [], max(0.0, due - time.monotonic()))
                now = time.monotonic()
                data = os.read(fd, 1024) if ready else b""
                if ready and not data:
                    break  # the terminal closed
                events, pending = decode(pending + data, final=not ready)
                acts = {keys.event(ev, now) for ev in events}
                if "quit" in acts:
                    break
                keys.tick(now)
                if now < due and "stop" not in acts:
                    continue
                due = max(due + period, now)
                if keys.held:
                    t = keys.twist()
                    send(t.vx, t.vy, t.omega)
                    zeros = ZEROS_AFTER
                elif zeros:
                    send(0.0, 0.0, 0.0)
                    zeros -= 1
                out.write("\r" + _line(keys, odom[-1] if odom else None) + "\x1b[K")
                out.flush()
        except KeyboardInterrupt:
            pass
        finally:
            send(0.0, 0.0, 0.0)  # whatever ended it: the robot stops now
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
            out.write(DISABLE + "\r\n")
            out.flush()
    return 0


def _line(keys: HeldKeys, odom: OdometryMsg | None) -> str:
    t = keys.twist()
    held = "driving" if keys.held else "idle"
    base = "no odometry from the base yet"
    if odom is not None:
        base = f"base at ({odom.x:+.2f}, {odom.y:+.2f}) m"
        if odom.estop:
            base += ", E-STOP latched"
    return (
        f"{held}: vx {t.vx:+.2f} vy {t.vy:+.2f} m/s omega {t.omega:+.2f} rad/s "
        f"(keys: {keys.speed_mps:.2f} m/s, {keys.turn_radps:.2f} rad/s); {base}"
    )
