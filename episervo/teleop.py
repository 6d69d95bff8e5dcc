"""Keyboard teleoperation as pure logic (no terminal, no Zenoh): which keys are held, and
the command they give. ``episervo teleop`` (:mod:`episervo_services.teleop`) feeds it the
terminal's bytes with their times and publishes :meth:`HeldKeys.twist` on ``base/teleop``.

A terminal reports key presses, not releases: a held key sends one press, then, after the
keyboard's repeat delay (typically 250-600 ms), repeats at about 30 Hz. So a key counts as
released when no press or repeat of it came for ``first_hold_s`` after its first press, or
``repeat_hold_s`` after a repeat. A terminal that speaks the kitty keyboard protocol (kitty,
foot, WezTerm, ghostty; asked for with :data:`ENABLE`) reports releases exactly, and these
end the hold at once. A focus-out report (xterm's focus events, also asked for) releases
every key: the robot stops when the terminal loses focus.

Keys (a holonomic base): ``w``/``s`` forward/back, ``a``/``d`` left/right, ``q``/``e``
turn left/right (the arrows: forward/back and turn), space stops at once, ``+``/``-``
scale the speeds by 1.25, ``x``, Esc or Ctrl-C ends.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from .checks import check_positive
from .control.types import Twist

#: ask the terminal for focus reports and for the kitty protocol (key events with their
#: type: press, repeat, release); terminals without either ignore the request
ENABLE = "\x1b[?1004h\x1b[>11u"
#: undo :data:`ENABLE` (sent at exit, whatever happened)
DISABLE = "\x1b[<u\x1b[?1004l"

#: direction of each motion key in the robot frame: (vx, vy, omega) signs
MOTION = {
    "w": (1, 0, 0),
    "s": (-1, 0, 0),
    "a": (0, 1, 0),
    "d": (0, -1, 0),
    "q": (0, 0, 1),
    "e": (0, 0, -1),
    "up": (1, 0, 0),
    "down": (-1, 0, 0),
    "left": (0, 0, 1),
    "right": (0, 0, -1),
}
_ARROWS = {"A": "up", "B": "down", "C": "right", "D": "left"}
#: kitty protocol: CSI code[:alternates] [; modifiers[:event]] u ; event 1 press, 2 repeat,
#: 3 release; arrows CSI 1 ; modifiers:event A-D
_KITTY = re.compile(rb"\x1b\[(\d+)(?::\d+)*(?:;(\d+)(?::(\d))?)?u")
_KITTY_ARROW = re.compile(rb"\x1b\[1;(\d+)(?::(\d))?([ABCD])")
_PLAIN_ARROW = re.compile(rb"\x1b\[([ABCD])")
_FOCUS_OUT, _FOCUS_IN = b"\x1b[O", b"\x1b[I"


@dataclass(frozen=True)
class KeyEvent:
    """key: a motion key (:data:`MOTION`), ``stop``, ``faster``, ``slower``, ``quit`` or
    ``focus_out``. kind: ``press``, ``repeat`` or ``release``. exact: it came in the kitty
    protocol, so the terminal reports the releases too."""

    key: str
    kind: str = "press"
    exact: bool = False


def _named(ch: str) -> str | None:
    if ch in MOTION:
        return ch
    return {" ": "stop", "+": "faster", "=": "faster", "-": "slower", "x": "quit"}.get(ch)


def decode(data: bytes, final: bool = False) -> tuple[list[KeyEvent], bytes]:
    """The key events in ``data`` (terminal input), and the bytes of an escape sequence not
    complete yet (to be fed again with what follows; ``final``: nothing follows, so a lone
    Esc is the Esc key). Unknown bytes are skipped."""
    out: list[KeyEvent] = []
    i = 0
    kinds = {None: "press", b"1": "press", b"2": "repeat", b"3": "release"}
    while i < len(data):
        b = data[i : i + 1]
        if b == b"\x03":  # Ctrl-C in raw mode
            out.append(KeyEvent("quit"))
            i += 1
            continue
        if b != b"\x1b":
            name = _named(b.decode("latin-1").lower())
            if name:
                out.append(KeyEvent(name))
            i += 1
            continue
        rest = data[i:]
        if rest in (b"\x1b", b"\x1b[") or (rest.startswith(b"\x1b[") and not _ends(rest)):
            if not final:
                return out, rest  # a sequence cut by the read: wait for its end
            if rest == b"\x1b":
                out.append(KeyEvent("quit"))
            return out, b""
        if rest.startswith(_FOCUS_OUT):
            out.append(KeyEvent("focus_out"))
            i += len(_FOCUS_OUT)
            continue
        if rest.startswith(_FOCUS_IN):
            i += len(_FOCUS_IN)
            continue
        m = _KITTY.match(rest)
        if m:
            code, kind = int(m.group(1)), kinds.get(m.group(3), "press")
            ctrl = m.group(2) is not None and (int(m.group(2)) - 1) & 4
            if code == 27 or (ctrl and code == ord("c")):
                name: str | None = "quit"
            else:
                name = _named(chr(code).lower()) if code < 0x110000 and not ctrl else None
            if name == "quit" and kind != "press":
                name = None  # Esc released: nothing more
            if name:
                out.append(KeyEvent(name, kind, exact=True))
            i += m.end()
            continue
        m = _KITTY_ARROW.match(rest) or _PLAIN_ARROW.match(rest)
        if m:
            letter = m.group(m.lastindex).decode()
            exact = m.re is _KITTY_ARROW
            kind = kinds.get(m.group(2), "press") if exact else "press"
            out.append(KeyEvent(_ARROWS[letter], kind, exact))
            i += m.end()
            continue
        if rest[1:2] != b"[":  # Esc alone (or Alt+key): end
            out.append(KeyEvent("quit"))
            i += 1
            continue
        j = _ends(rest)
        i += j if j else len(rest)  # an unknown sequence: skipped whole
    return out, b""


def _ends(seq: bytes) -> int:
    """Length of the CSI sequence at the start of ``seq`` (0: not complete)."""
    for j in range(2, len(seq)):
        if 0x40 <= seq[j] <= 0x7E:
            return j + 1
    return 0


@dataclass(kw_only=True)
class HeldKeys:
    """The motion keys held now, from key events and their times (monotonic s).

    speed_mps, turn_radps: the command of one key; first_hold_s, repeat_hold_s: how long a
    key counts as held after its first press and after a repeat (module docstring)."""

    speed_mps: float = 0.3
    turn_radps: float = 0.6
    first_hold_s: float = 0.7
    repeat_hold_s: float = 0.15
    #: key -> (time of its last press or repeat, whether it has repeated)
    held: dict[str, tuple[float, bool]] = field(default_factory=dict)
    #: the terminal reports releases (kitty protocol): held until released, not timed
    exact: bool = False

    def __post_init__(self):
        for name in ("speed_mps", "turn_radps", "first_hold_s", "repeat_hold_s"):
            check_positive(getattr(self, name), name)

    def event(self, ev: KeyEvent, now: float) -> str | None:
        """Apply one event; returns ``quit`` or ``stop`` when it asks for that."""
        self.exact = self.exact or ev.exact
        if ev.kind == "release":
            self.held.pop(ev.key, None)
            return None
        if ev.key in MOTION:
            again = ev.kind == "repeat" or ev.key in self.held
            self.held[ev.key] = (now, again)
            return None
        if ev.key in ("quit", "stop", "focus_out"):
            self.held.clear()
            return "quit" if ev.key == "quit" else "stop"
        scale = 1.25 if ev.key == "faster" else 0.8
        self.speed_mps *= scale
        self.turn_radps *= scale
        return None

    def tick(self, now: float) -> None:
        """Release the keys that stopped repeating (not with exact releases)."""
        if self.exact:
            return
        for key, (t, again) in list(self.held.items()):
            if now - t > (self.repeat_hold_s if again else self.first_hold_s):
                del self.held[key]

    def twist(self) -> Twist:
        """The command of the keys held (opposite keys cancel), robot frame."""
        vx = sum(MOTION[k][0] for k in self.held)
        vy = sum(MOTION[k][1] for k in self.held)
        w = sum(MOTION[k][2] for k in self.held)
        return Twist(
            self.speed_mps * max(-1, min(1, vx)),
            self.speed_mps * max(-1, min(1, vy)),
            self.turn_radps * max(-1, min(1, w)),
        )
