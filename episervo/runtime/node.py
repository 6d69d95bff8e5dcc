"""The node runtime: the one place in the project that opens a Zenoh session.

Every service, tool, recorder, replay and the launcher's monitor is a :class:`Node`. A node
owns its session and everything declared on it, and gives:

- typed subscriptions that decode and validate every payload, count what arrived, and log
  and count (never raise) what was malformed; raw subscriptions for the recorder;
- newest-message receivers (:meth:`Node.latest`) for loops slower than their input;
- publishers that count what they sent (:mod:`.publishers`); waiting for subscribers with
  Zenoh's matching listener, not by polling;
- queryables, queries, latched values and liveliness queries (:mod:`.queries`);
- timers paced by the runtime on monotonic deadlines;
- its liveliness token ``episervo/<robot>/alive/<name>`` and status queryable
  ``episervo/<robot>/<name>/status`` (JSON: name, pid, counters and ``status()``);
- at exit, ``<run_dir>/<name>.counters.json`` with the same record, and a clean close
  (handlers finish, nothing is published after the final counters, the last messages are
  flushed to the router).

Use it as a context manager; subclasses put their declarations in :meth:`Node.setup` and
their work in :meth:`Node.run` (default: serve until stopped).
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from typing import Any, Callable

import zenoh

from ..errors import ConfigError, MessageError, RouterUnreachable
from ..messages import Message
from ..params import flat_values
from .counters import Counters, write_counters
from .keys import Keys
from .options import ZenohOptions, zenoh_config
from .params import ParamServer
from .publishers import Publisher
from .queries import Queries
from .receivers import Latest
from .zenoh_errors import explain

log = logging.getLogger("episervo")


#: nodes a robot has one of: a second one, started by hand into a found launch, is refused
UNIQUE_NODES = ("base", "camera", "tracker", "controller")


class Node(Queries):
    """One participant on the robot's Zenoh network (see the module docstring).

    name: the node's name (token, status key, counters file). opt: where to connect.
    stop: set it to end the node (SIGINT/SIGTERM set it, see :func:`run_node`).
    liveliness: declare the token and status queryable (a router or a tool may not)."""

    def __init__(
        self,
        name: str,
        opt: ZenohOptions,
        stop: threading.Event | None = None,
        liveliness: bool = True,
    ):
        self.name, self.opt = name, opt
        self.keys = Keys(opt.robot)
        self.counters = Counters()
        self.stop = stop or threading.Event()
        self.liveliness = liveliness
        self.session: zenoh.Session | None = None
        self._decls: list = []
        self._latest: list[Latest] = []
        self._threads: list[threading.Thread] = []
        self._closed = threading.Event()
        self._rx = threading.local()
        self._inflight = threading.Condition()
        self._running = 0  # subscriber handlers running now
        self._params: ParamServer | None = None
        self._at_exit: list[Callable[[], None]] = []

    # ---------------------------------------------------------------- lifecycle
    def setup(self) -> None:
        """Declare subscriptions, publishers, queryables and timers (session is open)."""

    def run(self) -> int:
        """The node's work once set up; by default serve callbacks and timers until stopped.
        Returns the process exit status."""
        self.stop.wait()
        return 0

    def status(self) -> dict:
        """Extra fields of the status reply and counters file."""
        return {}

    def declare_params(self, config: Any, apply: Callable[[Any], int | None] | None = None):
        """This node runs with ``config`` (a configuration of :mod:`episervo.params`): it
        answers ``<name>/params``, publishes them there at start and on change, and takes
        changes on ``<name>/params/set`` (:class:`~episervo.runtime.params.ParamServer`):
        ``apply(new)`` makes a live change take effect and returns the newest frame seq it
        had processed (None: no frames); without it, nothing changes live. Call it in
        ``__init__`` or ``setup``."""
        self._params = ParamServer(self, config, apply)

    @property
    def params(self) -> Any:
        """The configuration given to :meth:`declare_params` as it is now (None without)."""
        return self._params.config if self._params is not None else None

    def __enter__(self) -> "Node":
        try:
            self.session = zenoh.open(zenoh_config(self.opt))
        except zenoh.ZError as exc:  # one line: the likely cause and the fix
            raise explain(exc, self.opt.connect, self.opt.config) from None
        try:
            self._refuse_a_second(self.name)
            self.setup()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        if self.liveliness:  # alive = set up: its subscriptions exist from now on
            if self._params is not None:
                self._params.declare()
            self._decls.append(
                self.session.declare_queryable(self.keys.status(self.name), self._on_status)
            )
            self._decls.append(self.session.liveliness().declare_token(self.keys.token(self.name)))
        return self

    def _refuse_a_second(self, name: str) -> None:
        """A node started by hand that found the launch by itself (no endpoint given) does
        not join as a second base, camera, tracker or controller of a robot that has one: it
        would drive the same base twice."""
        if not (self.opt.joined and self.liveliness and name in UNIQUE_NODES):
            return
        if name in self.alive(name, timeout=1.0):
            raise ConfigError(
                f"robot {self.opt.robot!r} (the launch in {self.opt.joined}) already has a "
                f"live {name}; stop that one first, or give --robot NAME / --connect ENDPOINT "
                "to join another robot"
            )

    def at_exit(self, release: Callable[[], None]) -> None:
        """Call ``release()`` once the node has closed (its session too), whatever failed:
        a resource of its own, as the recorder's file or the viewer's server. Last given,
        first called."""
        self._at_exit.append(release)

    def __exit__(self, *exc) -> None:
        try:
            self._close()
        finally:
            for release in reversed(self._at_exit):
                release()

    def _close(self) -> None:
        self.stop.set()
        self._closed.set()
        for th in self._threads:
            if th is not threading.current_thread():
                th.join(2.0)
        # let handlers already running finish (new samples are ignored from now on), so that
        # nothing is published after the final counters below
        with self._inflight:
            self._inflight.wait_for(lambda: self._running == 0, 2.0)
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except Exception:  # already gone with a closing session
                pass
        self._decls.clear()
        if self.session is not None:
            self.flush()
        record = self.record()
        if self._params is not None:  # what it ran with, beside what it counted
            record["params"] = flat_values(self._params.config)
        log.info("%s final counters %s", self.name, json.dumps(record["counters"]))
        if self.opt.run_dir and self.liveliness:
            try:
                write_counters(self.opt.run_dir, self.name, record)
            except OSError as exc:
                log.error("%s: cannot write counters to %s: %s", self.name, self.opt.run_dir, exc)
        if self.session is not None:
            self.session.close()
            self.session = None

    def record(self) -> dict:
        """What the status queryable answers and the counters file holds."""
        st: dict[str, Any] = {
            "service": self.name,
            "pid": os.getpid(),
            "counters": self.counters.snapshot(),
        }
        try:
            st.update(self.status())
        except Exception as exc:  # a status bug must not hide the counters
            st["status_error"] = f"{type(exc).__name__}: {exc}"
        return st

    def _on_status(self, query) -> None:
        query.reply(self.keys.status(self.name), json.dumps(self.record(), default=float).encode())

    # ---------------------------------------------------------------- publishing
    def publisher(self, key: str, block: bool = False) -> Publisher:
        """block: blocking congestion control (a replay: nothing dropped in transit)."""
        kw = {"congestion_control": zenoh.CongestionControl.BLOCK} if block else {}
        pub = self.session.declare_publisher(key, **kw)
        self._decls.append(pub)
        return Publisher(self, key, pub)

    def wait_matched(self, pubs: list[Publisher], timeout: float = 2.0) -> bool:
        """Wait (bounded) until every publisher has a subscriber, with Zenoh's matching
        listener: a new session publishing at once can lose its first messages while routes
        are being learnt. False on timeout or stop."""
        ready = threading.Event()
        listeners = []

        def check(_status=None) -> None:
            if all(p.matched for p in pubs):
                ready.set()

        for p in pubs:
            listeners.append(p.zpub.declare_matching_listener(check))
        check()
        end = time.monotonic() + timeout
        while not ready.is_set() and not self.stop.is_set() and time.monotonic() < end:
            ready.wait(min(0.1, max(0.0, end - time.monotonic())))
        for lst in listeners:
            try:
                lst.undeclare()
            except Exception:
                pass
        return ready.is_set()

    def wait_router(self, timeout: float = 5.0) -> bool:
        """Wait (bounded) until this session is connected to a router: a query made before
        that reaches nobody."""
        end = time.monotonic() + timeout
        while not self.stop.is_set():
            if list(self.session.info.routers_zid()):
                return True
            if time.monotonic() >= end:
                return False
            self.stop.wait(0.02)
        return False

    def need_router(self, timeout: float) -> None:
        """:meth:`wait_router`, or RouterUnreachable naming where it looked (a node that is
        nothing without a router: a recorder would write an empty file)."""
        if not self.wait_router(timeout):
            raise RouterUnreachable(self.opt.connect, f"no router within {timeout:g} s")

    def flush(self, timeout: float = 1.0) -> bool:
        """Barrier: a query on a key nobody serves travels behind everything this session has
        published, so once the router has answered it those messages have left the process.
        Bounded by ``timeout``; False if no answer came."""
        t_end = time.monotonic() + timeout
        try:
            for _ in self.session.get(f"{self.keys.root}/_flush/{self.name}", timeout=timeout):
                pass
        except Exception:  # a closing or disconnected session: nothing more to flush
            return False
        return time.monotonic() < t_end

    # ---------------------------------------------------------------- receiving
    def warn_counted(self, counter: str, fmt: str, *args) -> None:
        self.counters.warn(self.name, counter, fmt, *args)

    @staticmethod
    def malformed_counter(key: str) -> str:
        return "malformed_" + key.rsplit("/", 2)[-2] + "_" + key.rsplit("/", 1)[-1]

    def decode(
        self,
        payload: bytes,
        key: str,
        cls: type[Message],
        counter: str,
        max_bytes: int | None = None,
    ):
        """The payload's message, or None after logging and counting a malformed one, or one
        larger than ``max_bytes`` (default ``cls.MAX_BYTES``; checked before decoding)."""
        limit = cls.MAX_BYTES if max_bytes is None else max_bytes
        if len(payload) > limit:
            self.warn_counted(
                "oversize_" + counter[len("malformed_") :],
                "%d-byte payload on %s rejected (limit %d)",
                len(payload),
                key,
                limit,
            )
            return None
        try:
            msg = cls.decode(payload)
        except MessageError as exc:
            self.warn_counted(counter, "malformed message on %s: %s", key, exc)
            return None
        except Exception as exc:  # whatever a hostile payload makes a decoder raise: counted
            self.warn_counted(
                counter, "malformed message on %s: %s: %s", key, type(exc).__name__, exc
            )
            return None
        self.counters.inc("received_" + cls.NAME)
        return msg

    def _guarded(self, key: str, work: Callable[[Any], None]):
        """A Zenoh callback that runs ``work(sample)`` unless the node is closing, counts a
        handler error instead of killing Zenoh's thread, and lets __exit__ wait for it."""

        def cb(sample) -> None:
            with self._inflight:
                if self._closed.is_set():
                    return  # shutting down: publish nothing more
                self._running += 1
            try:
                self._rx.t = time.perf_counter()
                work(sample)
            except Exception:
                self.counters.inc("handler_errors")
                log.exception("%s: error handling %s", self.name, key)
            finally:
                with self._inflight:
                    self._running -= 1
                    self._inflight.notify_all()

        return cb

    def subscribe(
        self,
        key: str,
        cls: type[Message],
        handler: Callable[[Any], None],
        max_bytes: int | None = None,
    ):
        """Typed subscription; ``handler(msg)`` runs on Zenoh's thread, so it must be short.
        max_bytes: reject larger payloads undecoded (default ``cls.MAX_BYTES``)."""
        counter = self.malformed_counter(key)

        def work(sample) -> None:
            msg = self.decode(
                sample.payload.to_bytes(), str(sample.key_expr), cls, counter, max_bytes
            )
            if msg is not None:
                handler(msg)

        sub = self.session.declare_subscriber(key, self._guarded(key, work))
        self._decls.append(sub)
        return sub

    def subscribe_bytes(self, key: str, handler: Callable[[str, bytes, int], None]):
        """Raw subscription: ``handler(key, payload, receive time ns)`` (the recorder)."""

        def work(sample) -> None:
            t = time.time_ns()
            handler(str(sample.key_expr), sample.payload.to_bytes(), t)

        sub = self.session.declare_subscriber(key, self._guarded(key, work))
        self._decls.append(sub)
        return sub

    def unsubscribe(self, sub) -> None:
        """Undeclare a subscription of :meth:`subscribe` or :meth:`subscribe_bytes` before
        the node closes (one needed for a while: the route node's camera images while it
        ranks its keys)."""
        if sub in self._decls:
            self._decls.remove(sub)
            sub.undeclare()

    def received_at(self) -> float:
        """perf_counter() when the message this thread is handling arrived (before decoding):
        in a ``subscribe`` handler, or after ``Latest.recv()`` returned."""
        return getattr(self._rx, "t", time.perf_counter())

    def latest(
        self, key: str, cls: type[Message], max_bytes: int | None = None, every: bool = False
    ) -> Latest:
        """A receiver for a loop slower than its input (see :class:`Latest`; ``every``: one
        that passes nothing over, for lockstep)."""
        r = Latest(self, key, cls, max_bytes, every)
        self._latest.append(r)
        self._decls.append(r.sub)
        if len(self._latest) == 1:
            self._thread(self._wake_on_stop, "stop-watch")
        return r

    def _wake_on_stop(self) -> None:
        # a blocked Latest.recv() only returns when a sample arrives: once stopped, send each
        # receiver a session-local empty sample until the node has left its with-block
        self.stop.wait()
        while not self._closed.is_set():
            for r in self._latest:
                r.wake()
            self._closed.wait(0.2)

    # ---------------------------------------------------------------- timers
    def notify_on_stop(self, cond: threading.Condition) -> None:
        """Notify ``cond`` once stopped: a loop waiting on it for a while (a lockstep base
        for its command) sees the stop at once, not at the end of its wait."""

        def watch() -> None:
            self.stop.wait()
            with cond:
                cond.notify_all()

        self._thread(watch, "stop-notify")

    def _thread(self, target: Callable[[], None], what: str) -> threading.Thread:
        th = threading.Thread(target=target, name=f"{self.name}-{what}", daemon=True)
        self._threads.append(th)
        th.start()
        return th

    def timer(self, period_s: float, fn: Callable[[], None], name: str = "timer"):
        """Call ``fn()`` every ``period_s`` on a runtime thread, on monotonic deadlines. A call
        that overruns its period skips the missed ticks (``timer_overruns_<name>``); an
        exception is logged and counted (``timer_errors_<name>``) and the timer goes on."""
        if not period_s > 0:
            raise ValueError(f"timer {name}: period must be > 0 s, got {period_s}")

        def loop() -> None:
            nxt = time.monotonic()
            while not self.stop.is_set():
                try:
                    fn()
                except Exception:
                    self.counters.inc(f"timer_errors_{name}")
                    log.exception("%s: timer %s failed", self.name, name)
                nxt += period_s
                now = time.monotonic()
                if now > nxt + period_s:
                    self.counters.inc(f"timer_overruns_{name}")
                    nxt = now
                self.stop.wait(max(0.0, nxt - now))

        return self._thread(loop, name)
