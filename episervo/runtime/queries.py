"""Queries and liveliness of a node: queryables, queries, extra tokens, who is alive.

A mixin of :class:`episervo.runtime.Node` (its methods are the node's): it uses the node's
session, declarations, stop event, decoder and keys."""

from __future__ import annotations

import threading
import time
from typing import Any, Callable

import zenoh

from ..messages import Message
from .keys import Keys
from .latched import Latched


class Queries:
    """Queryables and queries (one reply, or a typed message asked until it answers, or
    handed on), a latched value, liveliness tokens and queries, and a watch on who comes and
    goes."""

    session: Any  # zenoh.Session once the node is entered
    keys: Keys
    stop: threading.Event
    _decls: list
    decode: Callable[..., Any]
    _guarded: Callable[..., Any]

    def queryable(self, key: str, reply: Callable[[], bytes | None]):
        """Serve ``reply()`` to every query on ``key`` (no reply while it returns None)."""

        def on_query(query) -> None:
            data = reply()
            if data is not None:
                query.reply(key, data)

        q = self.session.declare_queryable(key, on_query)
        self._decls.append(q)
        return q

    def latched(self, key: str, counter: str) -> Latched:
        """A value on ``key`` published when set and answered to every query on it (see
        :class:`~episervo.runtime.latched.Latched`; ``counter``: what a publication counts)."""
        return Latched(self, key, counter)  # type: ignore[arg-type]

    def query(
        self, key: str, timeout: float, payload: bytes | None = None
    ) -> list[tuple[str, bytes]]:
        """(key, payload) of the replies to one query on ``key`` within ``timeout``
        (``payload``: the query's own, e.g. a parameter change)."""
        out = []
        kw = {} if payload is None else {"payload": payload}
        for rep in self.session.get(key, timeout=timeout, **kw):
            if rep.ok is not None:
                out.append((str(rep.ok.key_expr), rep.ok.payload.to_bytes()))
        return out

    def query_message(self, key: str, cls: type[Message], timeout: float):
        """Ask ``key`` until a valid ``cls`` answers (every 0.2 s, up to ``timeout`` or stop);
        malformed replies are counted (``malformed_reply_<key tail>``) and skipped."""
        end = time.monotonic() + timeout
        counter = "malformed_reply_" + key.rsplit("/", 1)[-1]
        while not self.stop.is_set() and time.monotonic() < end:
            for k, data in self.query(key, min(1.0, max(0.05, end - time.monotonic()))):
                msg = self.decode(data, k, cls, counter)
                if msg is not None:
                    return msg
            self.stop.wait(0.2)
        return None

    def ask(self, key: str, cls: type[Message], handler: Callable[[Any], None], timeout: float):
        """``handler(msg)`` with what ``key`` answers (:meth:`query_message`), if a valid
        ``cls`` does within ``timeout``: a latched value published before this node joined.
        Returns the message, or None."""
        msg = self.query_message(key, cls, timeout)
        if msg is not None:
            handler(msg)
        return msg

    def declare_token(self, key: str):
        """An extra liveliness token on ``key`` (undeclared when the node exits)."""
        tok = self.session.liveliness().declare_token(key)
        self._decls.append(tok)
        return tok

    def liveliness_query(self, key: str, timeout: float = 0.5) -> list[tuple[str, bytes]]:
        """(key, b"") of every live token matching ``key``."""
        return [
            (str(r.ok.key_expr), b"")
            for r in self.session.liveliness().get(key, timeout=timeout)
            if r.ok is not None
        ]

    def alive(self, pattern: str = "*", timeout: float = 0.5) -> list[str]:
        """Names of the live nodes of this robot matching ``pattern``."""
        found = self.liveliness_query(self.keys.token(pattern), timeout)
        return sorted({k.rsplit("/", 1)[-1] for k, _ in found})

    def watch_alive(self, pattern: str, handler: Callable[[str, bool], None]):
        """``handler(name, alive)`` on Zenoh's thread whenever the token of a node of this
        robot matching ``pattern`` appears (True) or goes (False), from now on. Two live
        nodes of one name hold one token: it goes when the last one does."""

        def work(sample) -> None:
            name = str(sample.key_expr).rsplit("/", 1)[-1]
            handler(name, sample.kind == zenoh.SampleKind.PUT)

        key = self.keys.token(pattern)
        sub = self.session.liveliness().declare_subscriber(key, self._guarded(key, work))
        self._decls.append(sub)
        return sub
