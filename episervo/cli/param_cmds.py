"""Parameter commands: ``param list|get|set`` on a running node over Zenoh, ``param doc``
(docs/parameters.md)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ..argtypes import positive_arg

#: what a command prints when the router dropped a set (a secure launch, not the operator)
REFUSED_BY_ACCESS = (
    "in a secure launch only the operator may set parameters: the router refused this "
    "identity's set (give --as operator, or the operator's --config)"
)


def _node(opt, timeout: float):
    from episervo.runtime import Node, as_tool

    return Node("param", as_tool(opt, timeout), liveliness=False)


def fetch(node, name: str, timeout: float) -> dict:
    """{node name: ParamsMsg} of node ``name`` ("*": every node that has parameters)."""
    from episervo.messages import ParamsMsg

    node.wait_router(min(2.0, timeout))
    if name != "*":
        m = node.query_message(node.keys.params(name), ParamsMsg, timeout)
        return {} if m is None else {m.node: m}
    out = {}
    for key, data in node.query(node.keys.params("*"), timeout):
        m = node.decode(data, key, ParamsMsg, "malformed_reply_params")
        if m is not None:
            out[m.node] = m
    return out


def send_set(node, name: str, changes: dict, timeout: float):
    """The answer (a ParamsMsg) of node ``name`` to ``changes``, or None if none came."""
    from episervo.messages import ParamsMsg

    req = ParamsMsg(stamp=time.time(), node=name, values=json.dumps(changes)).encode()
    for key, data in node.query(node.keys.params_set(name), timeout, payload=req):
        m = node.decode(data, key, ParamsMsg, "malformed_reply_params_set")
        if m is not None:
            return m
    return None


def _missing(opt, name: str, timeout: float) -> str:
    from episervo.node_params import NODE_PARAMS

    return (
        f"no node {name!r} of robot {opt.robot!r} answered its parameters within {timeout:g} s "
        f"(`episervo status` lists the nodes alive; those with parameters: "
        f"{', '.join(NODE_PARAMS)})"
    )


def _fetch_or_say(node, opt, name: str, timeout: float) -> dict:
    """:func:`fetch`, saying on stderr in one line which node did not answer (empty then)."""
    found = fetch(node, name, timeout)
    if not found:
        print(f"episervo param: {_missing(opt, name, timeout)}", file=sys.stderr)
    return found


def cmd_param_list(args) -> int:
    from episervo.runtime import zenoh_options

    opt = zenoh_options(args)
    with _node(opt, args.timeout) as node:
        found = _fetch_or_say(node, opt, args.node or "*", args.timeout)
    if not found:
        return 1
    if args.json:
        print(
            json.dumps(
                {
                    n: {"values": json.loads(m.values), "live": json.loads(m.live or "[]")}
                    for n, m in found.items()
                },
                indent=2,
            )
        )
        return 0
    for n, m in sorted(found.items()):
        values, live = json.loads(m.values), set(json.loads(m.live or "[]"))
        w = max((len(k) for k in values), default=0)
        print(f"{n}:")
        for k, v in values.items():
            print(f"  {k:<{w}}  {json.dumps(v):<22} {'live' if k in live else 'at start'}")
    return 0


def cmd_param_get(args) -> int:
    from episervo.runtime import zenoh_options

    opt = zenoh_options(args)
    with _node(opt, args.timeout) as node:
        found = _fetch_or_say(node, opt, args.node, args.timeout)
    if not found:
        return 1
    values = json.loads(found[args.node].values)
    if args.key not in values:
        from episervo.suggest import did_you_mean

        print(
            f"episervo param: {args.node} has no parameter {args.key!r}"
            f"{did_you_mean(args.key, values)} (`episervo param list {args.node}`)",
            file=sys.stderr,
        )
        return 2
    print(json.dumps(values[args.key]))
    return 0


def cmd_param_set(args) -> int:
    from episervo.runtime import zenoh_options

    opt = zenoh_options(args)
    with _node(opt, args.timeout) as node:
        found = _fetch_or_say(node, opt, args.node, args.timeout)
        if not found:
            return 1
        before = json.loads(found[args.node].values)
        answer = send_set(node, args.node, {args.key: args.value}, args.timeout)
    if answer is None:
        print(
            f"episervo param: {args.node} answered `param get` but not this set within "
            f"{args.timeout:g} s: {REFUSED_BY_ACCESS}",
            file=sys.stderr,
        )
        return 1
    if not answer.ok:
        print(f"episervo param: refused: {answer.reason}", file=sys.stderr)
        return 1
    now = json.loads(answer.values)
    after = (
        f"; the frames after {answer.last_frame} run with it"
        if answer.last_frame is not None
        else "; from its next frame"
    )
    print(
        f"{args.node}.{args.key} = {json.dumps(now.get(args.key))} "
        f"(was {json.dumps(before.get(args.key))}){after}"
    )
    return 0


def cmd_param_doc(args) -> int:
    from episervo.node_params import markdown_reference

    text = markdown_reference()
    if args.output in (None, "-"):
        sys.stdout.write(text)
        return 0
    Path(args.output).write_text(text)
    print(f"wrote {args.output}")
    return 0


def register(sub) -> None:
    from episervo.runtime import add_zenoh_args

    pa = sub.add_parser(
        "param",
        help="the parameters of a running node: list, get, set (docs/parameters.md)",
        description="Read and change the parameters of the running robot's nodes over "
        "Zenoh. A live parameter takes effect at the node's next frame; any other is refused "
        "with the reason (set it in the launch file). In a secure launch only the operator may "
        "set.",
    )
    ps = pa.add_subparsers(dest="param_command", metavar="ACTION")
    ps.required = True
    ls = ps.add_parser("list", help="every parameter of a node (default: of every node)")
    ls.add_argument("node", nargs="?", default=None, help="controller, tracker, base, camera")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=cmd_param_list)
    gt = ps.add_parser("get", help="one parameter's value")
    gt.add_argument("node")
    gt.add_argument("key", help="e.g. alpha, limits.v_max")
    gt.set_defaults(func=cmd_param_get)
    st = ps.add_parser("set", help="change a live parameter of a running node")
    st.add_argument("node")
    st.add_argument("key")
    st.add_argument("value", help="read as the parameter's type (true/false, a number, text)")
    st.set_defaults(func=cmd_param_set)
    for p, who in ((ls, "viewer"), (gt, "viewer"), (st, "operator")):
        add_zenoh_args(p, identity=who)
        p.add_argument(
            "--timeout", type=positive_arg, default=5.0, help="seconds to wait for the node"
        )
    dc = ps.add_parser("doc", help="write docs/parameters.md (every node's parameters)")
    dc.add_argument("-o", "--output", default=None, metavar="FILE", help="default: stdout")
    dc.set_defaults(func=cmd_param_doc)
