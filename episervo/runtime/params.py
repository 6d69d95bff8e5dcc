"""A node's parameters at run time (docs/parameters.md).

How a node's configuration reaches it (which one each node runs with is
:mod:`episervo.node_params`'s table)
(``--param KEY=VALUE`` flags, which a launch file's ``[process.params]`` and ``episervo
launch --set`` become), and :class:`ParamServer`, which every node that declares its
configuration (:meth:`episervo.runtime.Node.declare_params`) runs:

- ``<node>/params`` (a queryable): a :class:`~episervo.messages.ParamsMsg` with every
  parameter and its value; the node also publishes it there at its start and after each
  change, so a recording holds what every node ran with;
- ``<node>/params/set`` (a queryable taking a ParamsMsg of changes): the changes are
  checked (key, type, range, the configuration's own rules); those that may change live are
  handed to the node, which takes them at its next frame; any other is refused with the
  reason. Only a query on exactly that key sets (a wildcard query that reaches it is
  refused), so a deployment's access control can tell a set from a get by its key.
"""

from __future__ import annotations

import json
import threading
import time
from typing import TYPE_CHECKING, Any, Callable

from ..errors import ConfigError, MessageError
from ..messages import ParamsMsg
from ..params import (
    checked_changes,
    flat_values,
    parse_value,
    spec_of,
    specs,
    text_of,
    with_changes,
)

if TYPE_CHECKING:
    from .node import Node


def param_args(values: dict[str, Any]) -> list[str]:
    """``--param KEY=VALUE`` for each parameter (values as :func:`text_of` writes them,
    which the node reads back exactly)."""
    out: list[str] = []
    for k, v in values.items():
        out += ["--param", f"{k}={text_of(v)}"]
    return out


def split_setting(text: str, what: str = "--param") -> tuple[str, str]:
    """``"KEY=VALUE"`` -> (KEY, VALUE); ConfigError for anything else."""
    key, eq, value = text.partition("=")
    if not eq or not key.strip():
        raise ConfigError(f"{what}: expected KEY=VALUE, got {text!r}")
    return key.strip(), value


def read_param_args(items: list[str] | None, cls: type, what: str = "--param") -> dict[str, Any]:
    """The ``--param KEY=VALUE`` flags of a node, checked against ``cls``: {key: value}."""
    out: dict[str, Any] = {}
    for text in items or ():
        key, value = split_setting(text, what)
        out[key] = parse_value(spec_of(cls, key, what), value, what)
    return out


def configured(base: Any, items: list[str] | None) -> Any:
    """``base`` (a configuration) with a node's ``--param`` flags applied."""
    return with_changes(base, read_param_args(items, type(base)), "--param")


class ParamServer:
    """The parameters of one node (see the module docstring). ``config``: what the node runs
    with; ``apply(new)``: make a live change take effect (under the node's own lock, at its
    next frame) and return the newest frame seq it had processed, or None. Without
    ``apply`` nothing changes live."""

    def __init__(self, node: "Node", config: Any, apply: Callable[[Any], int | None] | None):
        self.node, self.config, self.apply = node, config, apply
        self.lock = threading.Lock()
        self.pub = None

    def live_keys(self) -> list[str]:
        if self.apply is None:
            return []
        return [k for k, s in specs(type(self.config)).items() if s.live]

    def message(self, **answer: Any) -> ParamsMsg:
        with self.lock:
            values = flat_values(self.config)
        return ParamsMsg(
            stamp=time.time(),
            node=self.node.name,
            values=json.dumps(values),
            live=json.dumps(self.live_keys()),
            **answer,
        )

    def change(self, changes: dict[str, Any]) -> ParamsMsg:
        """Take ``changes`` (key -> value, typed or text) if every one may change live and
        the whole is valid; the answer (ok, or the reason it was refused)."""
        name, cls = self.node.name, type(self.config)
        try:
            if not changes:
                raise ConfigError("no parameter given")
            ch = checked_changes(cls, changes, name)
            live = set(self.live_keys())
            for key in ch:
                if key not in live:
                    why = specs(cls)[key].param.why
                    raise ConfigError(
                        f"{name}.{key} {why}; set it in the launch file ([process.params], or "
                        f"episervo launch --set {name}.{key}=VALUE)"
                    )
            with self.lock:
                new = with_changes(self.config, ch, name)
                last = self.apply(new) if self.apply is not None else None
                self.config = new
        except ConfigError as exc:
            self.node.counters.inc("params_refused")
            return self.message(ok=False, reason=str(exc))
        self.node.warn_counted(  # counted and logged (the first few, then every 1000th)
            "params_changed",
            "parameters changed: %s",
            ", ".join(f"{k}={v}" for k, v in ch.items()),
        )
        self._current = self.message()
        if self.pub is not None:
            self.pub.put(self._current)
        return self.message(ok=True, last_frame=last)

    # ------------------------------------------------------------------ over Zenoh
    def declare(self) -> None:
        """The queryables and the publisher; the first announcement once someone listens
        (a recorder: its route can take a moment to reach a new session)."""
        node, keys = self.node, self.node.keys
        #: the parameters as announced (published and answered: the same bytes, stamped
        #: when they took effect, so a recording holds one message whichever way it came)
        self._current = self.message()
        node.queryable(keys.params(node.name), lambda: self._current.encode())
        set_key = keys.params_set(node.name)
        q = node.session.declare_queryable(set_key, node._guarded(set_key, self._on_set))
        node._decls.append(q)
        self.pub = node.publisher(keys.params(node.name))
        node._thread(self._announce, "announce-params")

    def _announce(self) -> None:
        if self.node.wait_matched([self.pub], 5.0):
            self.pub.put(self._current)

    def _on_set(self, query) -> None:
        key = self.node.keys.params_set(self.node.name)
        if str(query.key_expr) != key:
            answer = self.message(ok=False, reason=f"a set names one node exactly: {key}")
        else:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            answer = self.request(payload)
        query.reply(key, answer.encode())

    def request(self, payload: bytes) -> ParamsMsg:
        """The answer to a set request's payload (a ParamsMsg whose values are the changes)."""
        try:
            req = ParamsMsg.decode(payload)
            changes = json.loads(req.values)
            if not isinstance(changes, dict):
                raise ValueError("values is not a JSON object")
        except (MessageError, ValueError) as exc:
            self.node.counters.inc("params_malformed")
            return self.message(ok=False, reason=f"malformed set request: {exc}")
        except (RecursionError, MemoryError):  # JSON nested thousands deep, or too big
            self.node.counters.inc("params_malformed")
            return self.message(ok=False, reason="malformed set request: values too deep or big")
        return self.change(changes)
