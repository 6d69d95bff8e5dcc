"""The base's command inputs: the controller's ``base/cmd_vel``, a person's ``base/teleop``
(which takes priority while it flows, :class:`~episervo.drivers.safety.BaseSafety`) and the
e-stop's ``base/estop/engage`` and ``base/estop/release``, each fed into the safety rules."""

from __future__ import annotations

import logging
from typing import Callable

from ..control.types import Twist
from ..messages import EstopMsg, TwistMsg
from ..runtime import Node
from .safety import TELEOPERATED, BaseSafety

log = logging.getLogger("episervo")


def subscribe_safety(
    node: Node,
    guard: BaseSafety,
    lock,
    now: Callable[[], float],
    on_command: Callable[[TwistMsg, bool], None] | None = None,
    on_estop: Callable[[bool, str], str | None] | None = None,
    teleop: bool = True,
) -> None:
    """Feed ``cmd_vel``, ``teleop`` (unless ``teleop`` is False: a lockstep base, whose
    commands are those of its frames) and ``estop`` of ``node``'s robot into ``guard`` (under
    ``lock``, a Lock or Condition shared with whatever reads ``guard``); ``now()`` is the
    guard's clock, s. Rejected commands are counted and logged (rate-limited), but for a
    controller's that a person's teleoperation overrides (counted by the guard, and said once
    as teleoperation begins); ``on_command(msg, accepted)`` runs under the lock after each
    controller command. ``on_estop(engage, reason)``, if given, handles
    each e-stop message instead (taking ``lock`` itself, e.g. :meth:`Estop.set
    <episervo.drivers.latch.Estop.set>`): it returns None, or why a release was refused
    (logged so)."""

    def on_cmd(m: TwistMsg) -> None:
        with lock:
            ok, why = guard.command(Twist(m.vx, m.vy, m.omega), now())
            if on_command is not None:
                on_command(m, ok)
        if not ok and why != TELEOPERATED:
            node.warn_counted("commands_rejected", "rejected command seq %d: %s", m.seq, why)

    def on_teleop(m: TwistMsg) -> None:
        with lock:
            t = now()
            began = not guard.teleoperated(t)
            ok, why = guard.command(Twist(m.vx, m.vy, m.omega), t, teleop=True)
        if not ok:
            node.warn_counted("teleop_rejected", "rejected teleop command: %s", why)
        elif began:
            log.info("%s: teleoperated (the controller's commands wait until it stops)", node.name)

    def estop_msg(m: EstopMsg, key_engages: bool) -> None:
        if m.engage != key_engages:  # the key decides; a payload saying otherwise is forged
            node.warn_counted(
                "estop_rejected",
                "e-stop message with engage=%s on %s rejected",
                m.engage,
                node.keys.estop_engage if key_engages else node.keys.estop_release,
            )
            return
        refused: str | None = None
        if on_estop is not None:
            refused = on_estop(m.engage, m.reason or "")
        else:
            with lock:
                if m.engage:
                    guard.engage_estop(m.reason or "")
                else:
                    guard.release_estop()
        if refused is not None:
            node.warn_counted("estop_release_refused", "e-stop release refused: %s", refused)
            return
        node.warn_counted(
            "estop_" + ("engaged" if m.engage else "released"),
            "e-stop %s%s",
            "ENGAGED" if m.engage else "released",
            f": {m.reason}" if m.engage and m.reason else "",
        )

    node.subscribe(node.keys.cmd_vel, TwistMsg, on_cmd)
    if teleop:
        node.subscribe(node.keys.teleop, TwistMsg, on_teleop)
    node.subscribe(node.keys.estop_engage, EstopMsg, lambda m: estop_msg(m, True))
    node.subscribe(node.keys.estop_release, EstopMsg, lambda m: estop_msg(m, False))
