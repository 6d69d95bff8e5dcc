"""Small clients behind ``episervo status``, ``teach`` and ``estop``: tool nodes (no
liveliness token of their own)."""

from __future__ import annotations

import json
import threading
import time
from typing import Callable

from episervo.messages import EstopMsg, ImageMsg, Message, OdometryMsg, TeachMsg
from episervo.runtime import Node, ZenohOptions, as_tool


def status(
    opt: ZenohOptions, timeout: float = 2.0, expect: tuple[str, ...] = ()
) -> dict[str, dict]:
    """Nodes alive under the robot namespace (liveliness) and their status replies.

    Asks until ``expect`` (node names) are all alive, or, without ``expect``, until any
    node answers; then queries every status at once. A node listed in ``expect`` that is
    not alive, or alive but silent within ``timeout`` (busy, e.g. working through a
    backlog), gets a ``status_error`` saying so instead of being left out."""
    with Node("status", as_tool(opt, timeout), liveliness=False) as node:
        return node_status(node, timeout, expect)


def fleet_status(opt: ZenohOptions, timeout: float = 2.0) -> dict[str, dict[str, dict]]:
    """Every robot on the network: {robot: {node: status}}, from the liveliness tokens
    ``episervo/*/alive/*`` and one status query per node (all at once). A node alive but
    silent within ``timeout`` gets a ``status_error``."""
    out: dict[str, dict[str, dict]] = {}
    with Node("status", as_tool(opt, timeout), liveliness=False) as node:
        node.wait_router(min(2.0, timeout))
        for key, _ in node.liveliness_query("episervo/*/alive/*", timeout):
            parts = key.split("/")
            if len(parts) == 4:
                out.setdefault(parts[1], {})[parts[3]] = {"alive": True}
        _ask_statuses(
            node,
            {
                f"episervo/{robot}/{name}/status": d
                for robot, nodes in out.items()
                for name, d in nodes.items()
            },
            timeout,
        )
    return out


def _ask_statuses(node: Node, into: dict[str, dict], timeout: float) -> None:
    """Query every status key of ``into`` at once (one busy node does not delay the
    others) and merge each JSON reply into its dict; a node that gives none, or an
    unreadable one, gets a ``status_error``."""
    pending = {key: node.session.get(key, timeout=timeout) for key in into}
    for key, replies in pending.items():
        d = into[key]
        for rep in replies:
            if rep.ok is not None:
                try:
                    d.update(json.loads(rep.ok.payload.to_bytes()))
                except ValueError:
                    d["status_error"] = "unreadable status reply"
        if "service" not in d and "status_error" not in d:
            d["status_error"] = f"alive, but no status reply within {timeout:.1f} s"


def node_status(node: Node, timeout: float = 2.0, expect: tuple[str, ...] = ()) -> dict:
    """:func:`status` over an open node's session (the launcher's own, at the end of a run)."""
    out: dict[str, dict] = {}
    # a new session may not have reached the router yet: ask again until the answers are
    # complete or the timeout passes
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for name in node.alive("*", timeout=max(0.1, end - time.monotonic())):
            out[name] = {"alive": True}
        if all(n in out for n in expect) if expect else out:
            break
        time.sleep(0.1)
    wait = max(0.5, end - time.monotonic())
    _ask_statuses(node, {node.keys.status(name): d for name, d in out.items()}, wait)
    for name in expect:
        out.setdefault(
            name, {"alive": False, "status_error": f"no liveliness token within {timeout:g} s"}
        )
    return out


def publish_confirmed(
    opt: ZenohOptions,
    key_attr: str,
    msg: Message,
    watch_attr: str,
    cls: type[Message],
    accept: Callable[[Message], bool],
    timeout: float,
    resend_s: float | None = None,
    ask_s: float | None = None,
) -> tuple[Message | None, float]:
    """Publish ``msg`` on ``key_attr`` and wait until a message on ``watch_attr`` passes
    ``accept``: (that message or None on timeout, seconds from the first publication).

    The watcher is declared before publishing, so the answer cannot be missed. The message
    is sent once a subscriber is known (bounded by ``timeout``), and again every ``resend_s``
    while unconfirmed (for idempotent commands such as the e-stop). ``ask_s``: also query
    ``watch_attr`` that often (where the answer is served too, as the desired image is), so
    an answer lost on its way still confirms."""
    got: list[Message] = []
    done = threading.Event()

    def on_answer(m: Message) -> None:
        if not done.is_set() and accept(m):
            got.append(m)
            done.set()

    t_first = t_done = None
    with Node(key_attr, as_tool(opt, timeout), liveliness=False) as node:
        node.subscribe(getattr(node.keys, watch_attr), cls, on_answer)
        pub = node.publisher(getattr(node.keys, key_attr))
        end = time.monotonic() + timeout
        if node.wait_matched([pub], timeout):
            t_first = time.monotonic()
            sent = False
            while not done.is_set() and time.monotonic() < end:
                if resend_s is not None or not sent:
                    pub.put(msg)
                    sent = True
                wait = resend_s or ask_s or max(0.0, end - time.monotonic())
                if not done.wait(min(wait, max(0.0, end - time.monotonic()))) and ask_s:
                    key = getattr(node.keys, watch_attr)
                    for k, data in node.query(key, min(1.0, ask_s)):
                        m = node.decode(data, k, cls, "malformed_reply_" + watch_attr)
                        if m is not None:
                            on_answer(m)
        t_done = time.monotonic()
    return (got[0] if got else None), (t_done - t_first if t_first else 0.0)


def teach(opt: ZenohOptions, timeout: float = 10.0) -> tuple[ImageMsg | None, float]:
    """Ask the tracker to take the next camera image as the desired one; returns the desired
    image it then announces on tracker/desired (None if none came within ``timeout``). The
    tracker also serves its desired image by query: one taught after the request (newer
    stamp) confirms too, should the announcement be lost."""
    # the desired image before the request, by query: a different one confirms (no clocks of
    # two hosts compared)
    with Node("teach-baseline", as_tool(opt, timeout), liveliness=False) as node:
        node.wait_router(min(2.0, timeout))
        before = {
            m.stamp
            for k, d in node.query(node.keys.desired, min(1.0, timeout))
            if (m := node.decode(d, k, ImageMsg, "malformed_reply_desired")) is not None
        }
    return publish_confirmed(
        opt,
        "teach",
        TeachMsg(time.time()),
        "desired",
        ImageMsg,
        lambda m: m.stamp not in before,
        timeout,
        ask_s=1.0,
    )


def estop(
    opt: ZenohOptions, engage: bool, reason: str = "", timeout: float = 2.0
) -> tuple[OdometryMsg | None, float]:
    """Engage or release the base's latched e-stop, resent every 0.1 s until the base's
    odometry shows it (returned; None if no base confirmed within ``timeout``)."""
    return publish_confirmed(
        opt,
        "estop_engage" if engage else "estop_release",
        EstopMsg(time.time(), engage, reason or None),
        "odom",
        OdometryMsg,
        lambda m: m.estop == engage,
        timeout,
        resend_s=0.1,
    )
