"""Keyboard teleoperation: the terminal's bytes to key events, held keys to a command, and
`episervo teleop` over a pseudo-terminal driving a base, which stops when the key is
released."""

from __future__ import annotations

import os
import threading

import pytest

from episervo.teleop import HeldKeys, KeyEvent, decode


def test_plain_keys_arrows_focus_and_sequences_cut_by_the_read():
    evs, rest = decode(b"wW d\x1b[A\x1b[D")  # caps lock on: the same keys
    assert [e.key for e in evs] == ["w", "w", "stop", "d", "up", "left"]
    assert rest == b""
    evs, rest = decode(b"q\x1b[")  # cut in the middle of an arrow
    assert [e.key for e in evs] == ["q"] and rest == b"\x1b["
    evs, rest = decode(rest + b"B")
    assert [e.key for e in evs] == ["down"] and rest == b""
    assert [e.key for e in decode(b"\x1b[O")[0]] == ["focus_out"]
    assert decode(b"\x1b[I")[0] == []  # focus back: nothing
    assert [e.key for e in decode(b"\x03")[0]] == ["quit"]
    assert [e.key for e in decode(b"x")[0]] == ["quit"]
    assert decode(b"\x1b")[1] == b"\x1b"  # Esc or the start of a sequence: wait
    assert [e.key for e in decode(b"\x1b", final=True)[0]] == ["quit"]  # nothing came: Esc
    assert [e.key for e in decode(b"+-=z9")[0]] == ["faster", "slower", "faster"]
    assert decode(b"\x1b[200~")[0] == []  # an unknown sequence: skipped whole


def test_kitty_protocol_gives_press_repeat_and_release():
    evs, _ = decode(b"\x1b[119u\x1b[119;1:2u\x1b[119;1:3u\x1b[1;1:3A\x1b[27u\x1b[99;5u")
    assert all(e.exact for e in evs)
    assert [(e.key, e.kind) for e in evs] == [
        ("w", "press"),
        ("w", "repeat"),
        ("w", "release"),
        ("up", "release"),
        ("quit", "press"),
        ("quit", "press"),  # Ctrl-C as the protocol reports it
    ]


def test_a_key_is_held_until_it_stops_repeating():
    k = HeldKeys(speed_mps=0.3, turn_radps=0.6, first_hold_s=0.7, repeat_hold_s=0.15)
    k.event(KeyEvent("w"), 0.0)
    k.tick(0.6)
    assert k.twist().vx == pytest.approx(0.3)  # within the keyboard's repeat delay
    k.tick(0.71)
    assert not k.held and k.twist().vx == 0.0  # a tap: released after the repeat delay
    k.event(KeyEvent("a"), 1.0)
    k.event(KeyEvent("a"), 1.5)  # the first repeat
    k.event(KeyEvent("e"), 1.5)
    k.tick(1.6)
    t = k.twist()
    assert (t.vx, t.vy, t.omega) == (0.0, pytest.approx(0.3), pytest.approx(-0.6))
    k.tick(1.66)  # a stopped, e pressed once: held for its repeat delay
    assert list(k.held) == ["e"]
    k.event(KeyEvent("w"), 2.0)
    k.event(KeyEvent("s"), 2.0)
    assert k.twist().vx == 0.0  # opposite keys cancel
    assert k.event(KeyEvent("focus_out"), 2.1) == "stop" and not k.held
    k.event(KeyEvent("faster"), 2.2)
    assert k.speed_mps == pytest.approx(0.375) and k.turn_radps == pytest.approx(0.75)


def test_with_exact_releases_a_key_is_held_until_released():
    k = HeldKeys()
    k.event(KeyEvent("d", "press", exact=True), 0.0)
    k.tick(5.0)
    assert k.held  # not timed once the terminal reports releases...
    k.event(KeyEvent("d", "release", exact=True), 5.0)
    assert not k.held
    k.event(KeyEvent("w", "press", exact=True), 6.0)
    k.tick(60.0)
    assert k.twist().vx > 0.0  # ...which it did
    with pytest.raises(ValueError, match="speed_mps"):
        HeldKeys(speed_mps=0.0)


class Screen:
    """What the tool writes to its terminal; ``ready`` once it wrote its help line (it then
    reads the keys: a key typed before is discarded with the terminal's input, as the tool
    puts it in raw mode)."""

    def __init__(self):
        self.text, self.ready = "", threading.Event()

    def write(self, s: str) -> None:
        self.text += s
        if "teleop:" in self.text:
            self.ready.set()

    def flush(self) -> None:
        pass


@pytest.mark.multiprocess
def test_teleop_in_a_terminal_drives_the_base_and_a_released_key_stops_it():
    """`teleop()` on a pseudo-terminal, its keys written by the test, against a realtime
    simulated base on a loopback router: a held key (a press and repeats, as a keyboard
    sends them) moves the base forward first over a controller's command to the left; once
    the key is released the base stops, and after its deadman the controller drives again.
    Ctrl-C ends the tool with a zero."""
    import pty

    from conftest import client, free_endpoint, router, wait_for
    from episervo.drivers import BaseNode
    from episervo.messages import OdometryMsg, TwistMsg
    from episervo.runtime import ZenohOptions
    from episervo_sim.devices import SimBase
    from episervo_services.teleop import teleop

    ep = free_endpoint()
    opt = ZenohOptions(connect=(ep,))
    master, slave = pty.openpty()
    odom: list[OdometryMsg] = []
    sent: list[TwistMsg] = []
    with router(ep), client(ep) as c:
        c.subscribe(c.keys.odom, OdometryMsg, odom.append)
        c.subscribe(c.keys.teleop, TwistMsg, sent.append)
        stop = threading.Event()
        base = BaseNode(SimBase((0.0, 0.0, 0.0)), opt, clock="realtime", stop=stop)
        tb = threading.Thread(target=lambda: base.__enter__().run(), daemon=True)
        tb.start()
        ctl = c.publisher(c.keys.cmd_vel)
        rc: list[int] = []
        tool_stop = threading.Event()
        out = Screen()
        with os.fdopen(slave, "r") as tty_in:
            tt = threading.Thread(
                target=lambda: rc.append(
                    teleop(opt, HeldKeys(speed_mps=0.3), stdin=tty_in, out=out, stop=tool_stop)
                ),
                daemon=True,
            )
            try:
                assert wait_for(lambda: len(odom) > 5, 30), "no odometry"
                tt.start()
                assert out.ready.wait(30), "the tool did not start"  # its help: it reads keys

                def controller_left(n: int) -> None:
                    ctl.put(TwistMsg(0.0, n, 0.0, 0.2, 0.0))

                os.write(master, b"w")  # the press; the controller starts once it drives
                assert wait_for(lambda: len(sent) > 0, 30), "the tool published nothing"
                y0 = odom[-1].y
                # the key held for about 1.5 s more: repeats every 30 ms
                for k in range(50):
                    controller_left(k)
                    os.write(master, b"w")
                    seen = len(odom)
                    assert wait_for(lambda: len(odom) > seen, 5)
                    threading.Event().wait(0.03)  # a keyboard's repeat period (the scenario)
                assert "driving: vx +0.30" in out.text and "base at (" in out.text, out.text[-300:]
                x1, y1 = odom[-1].x, odom[-1].y
                assert x1 > 0.1 and abs(y1 - y0) < 1e-9, (x1, y1)  # forward, not to the left
                # released: the tool sends zeros, the base stops at once (not at its deadman)
                n_sent = len(sent)
                assert wait_for(lambda: len(sent) >= n_sent + 3, 5)
                assert wait_for(lambda: odom[-1].vx == 0.0, 5), odom[-1]
                assert all(m.vx == m.vy == m.omega == 0.0 for m in sent[-3:])
                # the person is gone: after the deadman the controller's commands are taken
                for k in range(50, 100):
                    controller_left(k)
                    seen = len(odom)
                    assert wait_for(lambda: len(odom) > seen, 5)
                assert odom[-1].y > y1 + 0.01, "the controller did not drive after teleop"
                safety = base.status()["safety"]
                assert safety["teleop_accepted"] >= 10 and safety["ignored_teleop"] >= 10
                os.write(master, b"\x03")  # Ctrl-C in the terminal's raw bytes
                tt.join(10)
                assert rc == [0]
                assert sent[-1].vx == sent[-1].vy == sent[-1].omega == 0.0
            finally:
                tool_stop.set()
                stop.set()
                tt.join(10)
                tb.join(10)
                base.__exit__(None, None, None)
                os.close(master)
