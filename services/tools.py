"""Small Zenoh clients behind ``episervo status``, ``teach`` and ``estop``."""

from __future__ import annotations

import json
import threading
import time
from typing import Callable

import zenoh

from episervo.errors import MessageError
from episervo.messages import EstopMsg, ImageMsg, Message, OdometryMsg, TeachMsg

from episervo.transport import Keys, ZenohOptions, zenoh_config


def status(opt: ZenohOptions, timeout: float = 2.0,
           expect: tuple[str, ...] = ()) -> dict[str, dict]:
    """Services alive under the robot namespace (liveliness) and their status replies.

    Asks until ``expect`` (service names) are all alive, or, without ``expect``, until any
    service answers; then queries every status at once. A service listed in ``expect`` that
    is not alive, or alive but silent within ``timeout`` (busy, e.g. working through a
    backlog), gets a ``status_error`` saying so instead of being left out."""
    keys = Keys(opt.robot)
    out: dict[str, dict] = {}
    with zenoh.open(zenoh_config(opt)) as s:
        # a new session may not have reached the router yet: ask again until the answers are
        # complete or the timeout passes
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for rep in s.liveliness().get(f"{keys.alive}/*", timeout=max(0.1, end -
                                                                           time.monotonic())):
                if rep.ok is not None:
                    out[str(rep.ok.key_expr).rsplit("/", 1)[-1]] = {"alive": True}
            if (all(n in out for n in expect) if expect else out):
                break
            time.sleep(0.1)
        # all status queries in flight together: one busy service does not delay the others
        wait = max(0.5, end - time.monotonic())
        pending = {name: s.get(keys.status(name), timeout=wait) for name in out}
        for name, replies in pending.items():
            for rep in replies:
                if rep.ok is not None:
                    try:
                        out[name].update(json.loads(rep.ok.payload.to_bytes()))
                    except ValueError:
                        out[name]["status_error"] = "unreadable status reply"
            if "service" not in out[name] and "status_error" not in out[name]:
                out[name]["status_error"] = f"alive, but no status reply within {wait:.1f} s"
    for name in expect:
        out.setdefault(name, {"alive": False,
                              "status_error": f"no liveliness token within {timeout:g} s"})
    return out


def publish_confirmed(opt: ZenohOptions, key_attr: str, payload: bytes, watch_attr: str,
                      cls: type[Message], accept: Callable[[Message], bool], timeout: float,
                      resend_s: float | None = None) -> tuple[Message | None, float]:
    """Publish ``payload`` on ``key_attr`` and wait until a message on ``watch_attr`` passes
    ``accept``: (that message or None on timeout, seconds from the first publication).

    The watcher is declared before publishing, so the answer cannot be missed. The payload
    is sent once a subscriber is known (bounded by ``timeout``), and again every ``resend_s``
    while unconfirmed (for idempotent commands such as the e-stop)."""
    keys = Keys(opt.robot)
    got: list[Message] = []
    done = threading.Event()

    def on_answer(sample) -> None:
        try:
            m = cls.decode(sample.payload.to_bytes())
        except MessageError:
            return
        if not done.is_set() and accept(m):
            got.append(m)
            done.set()

    with zenoh.open(zenoh_config(opt)) as s:
        sub = s.declare_subscriber(getattr(keys, watch_attr), on_answer)
        pub = s.declare_publisher(getattr(keys, key_attr))
        end = time.monotonic() + timeout
        t_first = None
        while not done.is_set() and time.monotonic() < end:
            if not pub.matching_status.matching:
                done.wait(0.01)
                continue
            if t_first is None or resend_s is not None:
                pub.put(payload)
                t_first = t_first or time.monotonic()
            done.wait(resend_s or max(0.0, end - time.monotonic()))
        t_done = time.monotonic()
        pub.undeclare()
        sub.undeclare()
    return (got[0] if got else None), (t_done - t_first if t_first else 0.0)


def teach(opt: ZenohOptions, timeout: float = 10.0) -> tuple[ImageMsg | None, float]:
    """Ask the tracker to take the next camera image as the desired one; returns the desired
    image it then announces on tracker/desired (None if none came within ``timeout``)."""
    return publish_confirmed(opt, "teach", TeachMsg(time.time()).encode(), "desired", ImageMsg,
                             lambda m: True, timeout)


def estop(opt: ZenohOptions, engage: bool, reason: str = "",
          timeout: float = 2.0) -> tuple[OdometryMsg | None, float]:
    """Engage or release the base's latched e-stop, resent every 0.1 s until the base's
    odometry shows it (returned; None if no base confirmed within ``timeout``)."""
    return publish_confirmed(opt, "estop", EstopMsg(time.time(), engage, reason or None).encode(),
                             "odom", OdometryMsg, lambda m: m.estop == engage, timeout,
                             resend_s=0.1)
