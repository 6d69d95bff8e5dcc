"""The roles of a deployment, what each may do, and the router's access control.

Everyone authenticated may subscribe, query and receive under ``episervo/<robot>/**``, and
engage the e-stop -- but a role that lists its own ``reads`` (the route node) may receive
only those keys, and not engage the e-stop. Beyond that a role may publish only the keys
listed for it, answer queries only on the keys it serves, and declare only its own liveliness token
(``alive/<role>``), status and parameter queryables (``<role>/status``, ``<role>/params``,
``<role>/params/set``) and publish its parameters (``<role>/params``). Only the operator may
set a node's parameters (a query on ``<node>/params/set``). Everything else is denied at
the router: a put or query is dropped where it enters, a declaration is refused whole.
Nodes are clients of the router, so the router sees every message (docs/security.md)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class RoleRights:
    """name: the role (and the node name its token and status use). put: key tails under
    ``episervo/<robot>/`` it may publish. serve: key tails it may answer queries on.
    node: True for a process of the robot (it declares a token and a status queryable);
    False for people and tools. does: one line for docs and the CLI. reads: key tails it
    may subscribe to, query and receive, and nothing else (None: everything under
    ``episervo/<robot>/``, and engage the e-stop, as everyone)."""

    name: str
    put: tuple[str, ...]
    serve: tuple[str, ...]
    node: bool
    does: str
    reads: tuple[str, ...] | None = None


ROLES: tuple[RoleRights, ...] = (
    RoleRights(
        name="controller",
        put=("base/cmd_vel", "controller/state"),
        serve=(),
        node=True,
        does="drives the base",
    ),
    RoleRights(
        name="camera",
        put=("camera/*",),
        serve=("camera/*",),
        node=True,
        does="images and the calibration",
    ),
    RoleRights(
        name="base",
        put=("base/odom", "sim/pose"),
        serve=(),
        node=True,
        does="odometry (and simulated pose)",
    ),
    RoleRights(
        name="tracker",
        put=("tracker/matches", "tracker/desired"),
        serve=("tracker/desired",),
        node=True,
        does="matched features and the desired image",
    ),
    RoleRights(
        name="recorder",
        put=(),
        serve=(),
        node=True,
        does="subscribes and queries only",
    ),
    RoleRights(
        name="judge",
        put=(),
        serve=(),
        node=True,
        does="simulation only: reads the ground truth",
    ),
    RoleRights(
        name="operator",
        put=("base/estop/release", "tracker/teach"),
        serve=(),
        node=False,
        does="releases the e-stop, teaches the goal",
    ),
    RoleRights(
        name="teleop",
        put=("base/teleop",),
        serve=(),
        node=False,
        does="drives the base by hand (first while its commands flow)",
    ),
    RoleRights(
        name="viewer",
        put=(),
        serve=(),
        node=False,
        does="subscribes and queries only",
    ),
    RoleRights(
        name="route",
        put=("tracker/desired/set", "route/state"),
        serve=(),
        node=True,
        does="gives the tracker a route's key images (ranked against the camera's view)",
        reads=("controller/state", "camera/calibration", "camera/image"),
    ),
)
#: what every authenticated participant may publish
EVERYONE_PUT = ("base/estop/engage",)
#: the roles that may change a node's parameters (a query on ``<node>/params/set``; reading
#: them, ``<node>/params``, is a query like any other)
PARAM_SETTERS = ("operator",)

#: message kinds of Zenoh 1.x access control
_RECEIVE = ("declare_subscriber", "query", "liveliness_query", "declare_liveliness_subscriber")
_ALL = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)


def role(name: str) -> RoleRights:
    for r in ROLES:
        if r.name == name:
            return r
    raise KeyError(f"no role {name!r}; roles: {[r.name for r in ROLES]}")


def common_name(robot: str, role_name: str) -> str:
    """The certificate common name of ``role_name`` on ``robot`` (what the ACL matches)."""
    return f"{role_name}.{robot}.episervo"


def _rule(rid: str, flow: str, messages, keys) -> dict:
    return {
        "id": rid,
        "permission": "allow",
        "flows": [flow],
        "messages": list(messages),
        "key_exprs": list(keys),
    }


def _own_reads(root: str, r: RoleRights) -> list[dict]:
    """The receiving rules of a role with its own ``reads``: it may subscribe to and query
    those keys (and its own flush, docs: a node's last messages), and the router delivers
    to it those keys, the subscribers of what it publishes (so its puts find them) and the
    queries of its status and parameters."""
    own = [f"{root}/{r.name}/{k}" for k in ("status", "params", "params/set")] if r.node else []
    flush = [f"{root}/_flush/{r.name}"]
    reads = [f"{root}/{k}" for k in r.reads or ()]
    puts = [f"{root}/{k}" for k in r.put]
    return [
        _rule(f"{r.name}-observe", "ingress", _RECEIVE, reads + flush),
        _rule(f"{r.name}-deliver", "egress", _ALL, reads + own + flush),
        _rule(f"{r.name}-matched", "egress", ["declare_subscriber"], puts),
    ]


def access_control(
    robot: str,
    roles: tuple[RoleRights, ...] = ROLES,
    linked: dict[str, tuple[str, ...]] | None = None,
) -> dict:
    """The router's ``access_control`` section (default deny) for ``robot``'s roles.

    linked: ``common name -> role names`` of linked routers (the two-host layout). A linked
    router carries the traffic of the roles whose clients it serves, which it has already
    checked against the same rules: it gets those roles' rights, and nothing beyond them."""
    linked = linked or {}
    root = f"episervo/{robot}"
    param_set = [f"{root}/*/params/set"]
    rules = [
        _rule("observe", "ingress", _RECEIVE, [f"{root}/**"]),
        _rule("deliver", "egress", _ALL, [f"{root}/**"]),
        _rule("engage-estop", "ingress", ["put"], [f"{root}/{k}" for k in EVERYONE_PUT]),
        # "observe" lets everyone query, and a set of parameters is a query on its own key:
        # denied to all but the setters (Zenoh merges the rules of every subject naming a
        # common name, and within them a deny wins); a node takes a set only on exactly
        # that key, so a wildcard query that reaches it sets nothing
        {**_rule("no-param-set", "ingress", ["query"], param_set), "permission": "deny"},
    ]
    everyone = [common_name(robot, r.name) for r in roles if r.reads is None] + list(linked)
    setters = [common_name(robot, n) for n in PARAM_SETTERS]
    setters += [cn for cn, carried in linked.items() if set(carried) & set(PARAM_SETTERS)]
    subjects = [
        {"id": "everyone", "cert_common_names": everyone},
        {"id": "not-param-setters", "cert_common_names": [c for c in everyone if c not in setters]},
    ]
    policies = [
        {"rules": ["observe", "deliver", "engage-estop"], "subjects": ["everyone"]},
        {"rules": ["no-param-set"], "subjects": ["not-param-setters"]},
    ]
    for r in roles:
        own: list[str] = []
        if r.put:
            own.append(f"{r.name}-put")
            rules.append(_rule(own[-1], "ingress", ["put"], [f"{root}/{k}" for k in r.put]))
        if r.node:  # its parameters, published at start and on change
            own.append(f"{r.name}-params")
            rules.append(_rule(own[-1], "ingress", ["put"], [f"{root}/{r.name}/params"]))
        if r.name in PARAM_SETTERS:
            own.append(f"{r.name}-param-set")
            rules.append(_rule(own[-1], "ingress", ["query"], param_set))
        node_keys = ("status", "params", "params/set")
        serve = [f"{root}/{k}" for k in r.serve] + (
            [f"{root}/{r.name}/{k}" for k in node_keys] if r.node else []
        )
        if serve:
            own.append(f"{r.name}-serve")
            rules.append(_rule(own[-1], "ingress", ["declare_queryable", "reply"], serve))
        if r.reads is not None:
            own += [f"{r.name}-observe", f"{r.name}-deliver", f"{r.name}-matched"]
            rules += _own_reads(root, r)
        if r.node:
            own.append(f"{r.name}-token")
            rules.append(
                _rule(own[-1], "ingress", ["liveliness_token"], [f"{root}/alive/{r.name}"])
            )
        if own:
            cns = [common_name(robot, r.name)]
            cns += [cn for cn, carried in linked.items() if r.name in carried]
            subjects.append({"id": r.name, "cert_common_names": cns})
            policies.append({"rules": own, "subjects": [r.name]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
