"""Small Zenoh clients behind ``episervo status``, ``teach`` and ``estop``."""

from __future__ import annotations

import json
import time

import zenoh

from episervo.messages import EstopMsg, TeachMsg

from episervo.transport import Keys, ZenohOptions, zenoh_config


def status(opt: ZenohOptions, timeout: float = 2.0) -> dict[str, dict]:
    """Services alive under the robot namespace (liveliness) and their status counters."""
    keys = Keys(opt.robot)
    out: dict[str, dict] = {}
    with zenoh.open(zenoh_config(opt)) as s:
        # a new session may not have reached the router yet: ask again until an answer comes
        # or the timeout passes
        end = time.monotonic() + timeout
        while not out and time.monotonic() < end:
            for rep in s.liveliness().get(f"{keys.alive}/*", timeout=timeout):
                if rep.ok is not None:
                    name = str(rep.ok.key_expr).rsplit("/", 1)[-1]
                    out[name] = {"alive": True}
            if not out:
                time.sleep(0.1)
        for name in list(out):
            for rep in s.get(keys.status(name), timeout=timeout):
                if rep.ok is not None:
                    try:
                        out[name].update(json.loads(rep.ok.payload.to_bytes()))
                    except ValueError:
                        out[name]["status_error"] = "unreadable status reply"
    return out


def publish_once(opt: ZenohOptions, key_attr: str, payload: bytes, wait_s: float = 1.0) -> None:
    keys = Keys(opt.robot)
    with zenoh.open(zenoh_config(opt)) as s:
        pub = s.declare_publisher(getattr(keys, key_attr))
        # give the session a moment to learn the subscribers (bounded), then publish
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and not pub.matching_status.matching:
            time.sleep(0.01)
        pub.put(payload)
        pub.undeclare()


def teach(opt: ZenohOptions) -> None:
    publish_once(opt, "teach", TeachMsg(time.time()).encode())


def estop(opt: ZenohOptions, engage: bool, reason: str = "") -> None:
    publish_once(opt, "estop", EstopMsg(time.time(), engage, reason or None).encode())

