"""Zenoh transport shared by the services and the driver SDK: flags and session, keys,
liveliness, status counters, malformed-message accounting, clean stop on SIGINT/SIGTERM.

Application layer: the pure core (camera, geometry, control) never imports this module."""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import statistics
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import zenoh

from episervo.errors import MessageError
from episervo.messages import CalibrationMsg, Message

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
log = logging.getLogger("episervo")


@dataclass(frozen=True)
class ZenohOptions:
    """connect / listen: endpoints (e.g. tcp/127.0.0.1:7447). config: a Zenoh JSON5 file
    (for a robot install: TLS, users, access control); mode: peer, client or router.
    robot: the namespace, keys are episervo/<robot>/..."""

    connect: tuple[str, ...] = (DEFAULT_ROUTER,)
    listen: tuple[str, ...] = ()
    config: str | None = None
    mode: str = "peer"
    robot: str = "sim"


def add_zenoh_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=f"endpoint to connect to (repeatable; default {DEFAULT_ROUTER})")
    g.add_argument("--listen", action="append", default=None, metavar="ENDPOINT")
    g.add_argument("--config", default=None, metavar="FILE.json5",
                   help="Zenoh configuration file (overrides the defaults)")
    g.add_argument("--mode", choices=("peer", "client", "router"), default="peer")
    g.add_argument("--robot", default="sim", help="robot namespace (default: sim)")


def zenoh_options(args) -> ZenohOptions:
    return ZenohOptions(connect=tuple(args.connect) if args.connect else (DEFAULT_ROUTER,),
                        listen=tuple(args.listen or ()), config=args.config, mode=args.mode,
                        robot=args.robot)


def zenoh_config(opt: ZenohOptions) -> zenoh.Config:
    """Loopback-friendly defaults: explicit endpoints, multicast scouting off. A config file,
    when given, is the base and the flags are applied on top."""
    conf = zenoh.Config.from_file(opt.config) if opt.config else zenoh.Config()
    conf.insert_json5("mode", json.dumps(opt.mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if opt.connect and opt.mode != "router":
        conf.insert_json5("connect/endpoints", json.dumps(list(opt.connect)))
    if opt.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(opt.listen)))
    return conf


class Keys:
    """Key expressions of one robot (docs/protocol.md)."""

    def __init__(self, robot: str):
        r = f"episervo/{robot}"
        self.root = r
        self.image = f"{r}/camera/image"
        self.calibration = f"{r}/camera/calibration"
        self.matches = f"{r}/tracker/matches"
        self.desired = f"{r}/tracker/desired"
        self.teach = f"{r}/tracker/teach"
        self.state = f"{r}/controller/state"
        self.cmd_vel = f"{r}/base/cmd_vel"
        self.odom = f"{r}/base/odom"
        self.estop = f"{r}/base/estop"
        self.pose = f"{r}/sim/pose"
        self.alive = f"{r}/alive"

    def status(self, service: str) -> str:
        return f"{self.root}/{service}/status"


@dataclass
class Counters:
    """Per-service counters, served as JSON on <root>/<service>/status."""

    values: dict[str, int] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def inc(self, name: str, n: int = 1) -> None:
        with self.lock:
            self.values[name] = self.values.get(name, 0) + n

    def snapshot(self) -> dict[str, int]:
        with self.lock:
            return dict(self.values)


class Service:
    """A running service: session, liveliness token, status queryable, counters, stop event.

    Use as a context manager. ``subscribe`` (a callback) and ``latest`` (a newest-sample
    receiver) decode every payload: a malformed one is logged (key and reason), counted and
    dropped, never raised.
    """

    def __init__(self, name: str, opt: ZenohOptions, stop: threading.Event | None = None):
        self.name, self.opt = name, opt
        self.keys = Keys(opt.robot)
        self.counters = Counters()
        self.stop = stop or threading.Event()
        self.session: zenoh.Session | None = None
        self._decls: list = []
        self._latest: list[Latest] = []
        self._watcher: threading.Thread | None = None
        self._closed = threading.Event()
        self._rx = threading.local()
        self._inflight = threading.Condition()
        self._running = 0                   # subscriber handlers running now
        self.extra_status: Callable[[], dict] | None = None

    def __enter__(self) -> "Service":
        self.session = zenoh.open(zenoh_config(self.opt))
        self._decls.append(self.session.liveliness().declare_token(
            f"{self.keys.alive}/{self.name}"))
        self._decls.append(self.session.declare_queryable(self.keys.status(self.name),
                                                          self._on_status))
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self._closed.set()
        if self._watcher is not None:
            self._watcher.join(2.0)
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
            flush_session(self.session, f"{self.keys.root}/_flush/{self.name}")
        # one parseable line with the final counters (the launcher collects them)
        log.info("%s final counters %s", self.name, json.dumps(self.counters.snapshot()))
        if self.session is not None:
            self.session.close()
            self.session = None

    def _on_status(self, query) -> None:
        st = {"service": self.name, "pid": os.getpid(), "counters": self.counters.snapshot()}
        if self.extra_status:
            st.update(self.extra_status())
        query.reply(self.keys.status(self.name), json.dumps(st).encode())

    def publisher(self, key: str):
        pub = self.session.declare_publisher(key)
        self._decls.append(pub)
        return pub

    def wait_for_subscribers(self, pubs, timeout: float = 2.0) -> bool:
        """Bounded wait until each publisher knows a subscriber: a new session publishing at
        once can lose its first messages while routes are being learnt."""
        end = time.monotonic() + timeout
        while time.monotonic() < end and not self.stop.is_set():
            if all(p.matching_status.matching for p in pubs):
                return True
            self.stop.wait(0.01)
        return False

    def _decode(self, sample, cls: type[Message], counter: str):
        """The sample's message, or None after logging and counting a malformed payload."""
        try:
            msg = cls.decode(sample.payload.to_bytes())
        except MessageError as exc:
            self.warn_counted(counter, "malformed message on %s: %s", sample.key_expr, exc)
            return None
        self.counters.inc("received_" + cls.NAME)
        return msg

    def warn_counted(self, counter: str, fmt: str, *args) -> None:
        """Count an event and log it: the first five, then every 1000th (a flood of bad input
        must not flood the log)."""
        self.counters.inc(counter)
        n = self.counters.values.get(counter, 0)
        if n <= 5 or n % 1000 == 0:
            log.warning("%s: " + fmt + " (%s #%d)", self.name, *args, counter, n)

    @staticmethod
    def _malformed_counter(key: str) -> str:
        return "malformed_" + key.rsplit("/", 2)[-2] + "_" + key.rsplit("/", 1)[-1]

    def subscribe(self, key: str, cls: type[Message], handler: Callable[[Message], None]):
        """Subscribe with decoding and malformed-message accounting; ``handler`` runs on
        Zenoh's thread, so it must be short."""
        counter = self._malformed_counter(key)

        def cb(sample) -> None:
            with self._inflight:
                if self._closed.is_set():
                    return                      # shutting down: publish nothing more
                self._running += 1
            try:
                self._rx.t = time.perf_counter()
                msg = self._decode(sample, cls, counter)
                if msg is not None:
                    handler(msg)
            except Exception:  # a handler bug must not kill the subscriber thread
                self.counters.inc("handler_errors")
                log.exception("%s: error handling %s", self.name, key)
            finally:
                with self._inflight:
                    self._running -= 1
                    self._inflight.notify_all()

        sub = self.session.declare_subscriber(key, cb)
        self._decls.append(sub)
        return sub

    def received_at(self) -> float:
        """perf_counter() when the message this thread is handling arrived (before decoding):
        in a ``subscribe`` handler, or after ``Latest.recv()`` returned."""
        return getattr(self._rx, "t", time.perf_counter())

    def latest(self, key: str, cls: type[Message]) -> "Latest":
        """A receiver for a loop that may be slower than its input: ``recv()`` returns the
        newest valid message that has arrived. Samples wait in a Zenoh FIFO channel (no Python
        callback or thread hand-off per sample); every queued one is decoded, so malformed
        payloads are all counted, and the valid ones it passes over are the caller's to count
        (e.g. from gaps in ``seq``)."""
        r = Latest(self, key, cls)
        self._latest.append(r)
        self._decls.append(r.sub)
        if self._watcher is None:
            self._watcher = threading.Thread(target=self._wake_on_stop, daemon=True,
                                             name=f"{self.name}-stop-watch")
            self._watcher.start()
        return r

    def _wake_on_stop(self) -> None:
        # a blocked Latest.recv() only returns when a sample arrives: once stopped, send each
        # receiver a session-local empty sample until the service has left its with-block
        self.stop.wait()
        while not self._closed.is_set():
            for r in self._latest:
                r.wake()
            self._closed.wait(0.2)

    def put(self, pub, msg: Message, counter: str | None = None) -> None:
        pub.put(msg.encode())
        self.counters.inc(counter or "published_" + msg.NAME)


def flush_session(session: zenoh.Session, key: str, timeout: float = 1.0) -> bool:
    """Barrier before closing a session: a query on ``key`` (which nobody serves) travels
    behind everything this session has published, so once the router has answered it, those
    messages have left the process (closing at once can drop the last ones). Bounded by
    ``timeout``; False if no answer came."""
    t_end = time.monotonic() + timeout
    try:
        for _ in session.get(key, timeout=timeout):
            pass
    except Exception:  # a closing or disconnected session: nothing more to flush
        return False
    return time.monotonic() < t_end


class FrameTimes:
    """Per-frame timings of a service over its last ``n`` frames, for its status: the
    algorithm's step and the rest of the frame's handling (decoding, encoding, publishing:
    from the message's arrival, :meth:`Service.received_at`, to the answer, minus the step)."""

    def __init__(self, svc: Service, n: int = 500):
        self.svc = svc
        self._step: deque[float] = deque(maxlen=n)
        self._io: deque[float] = deque(maxlen=n)
        self._age: deque[float] = deque(maxlen=n)

    def step(self, ms: float) -> None:
        self._step.append(ms)

    def age(self, stamp: float) -> None:
        """Record the age of the image a frame came from (epoch-stamped, realtime only)."""
        self._age.append((time.time() - stamp) * 1e3)

    def answered(self, step_ms: float) -> None:
        """Call once the frame's answer is published (``step_ms``: its step)."""
        self._io.append((time.perf_counter() - self.svc.received_at()) * 1e3 - step_ms)

    def status(self) -> dict:
        # list() copies atomically: the status queryable runs on another thread
        step, io, age = list(self._step), list(self._io), sorted(self._age)
        out = {"step_ms_p50": statistics.median(step) if step else None,
               "io_ms_p50": statistics.median(io) if io else None}
        if age:
            out.update(image_age_ms_p50=statistics.median(age),
                       image_age_ms_p95=age[min(len(age) - 1, int(0.95 * len(age)))])
        return out


class Latest:
    """Newest-message receiver of :meth:`Service.latest`."""

    CAPACITY = 32   # samples queued inside Zenoh; when full, Zenoh's thread waits for us

    def __init__(self, svc: Service, key: str, cls: type[Message]):
        self.svc, self.key, self.cls = svc, key, cls
        self.counter = svc._malformed_counter(key)
        self.sub = svc.session.declare_subscriber(key, zenoh.handlers.FifoChannel(self.CAPACITY))

    def recv(self) -> Message | None:
        """Block until a valid message has arrived and return the newest one queued
        (malformed ones are counted and skipped); None once the service is stopping."""
        newest = None
        while newest is None and not self.svc.stop.is_set():
            sample = self.sub.recv()
            while sample is not None and not self.svc.stop.is_set():
                t = time.perf_counter()
                msg = self.svc._decode(sample, self.cls, self.counter)
                if msg is not None:
                    newest, self.svc._rx.t = msg, t
                sample = self.sub.try_recv()
        return None if self.svc.stop.is_set() else newest

    def wake(self) -> None:
        try:
            self.svc.session.put(self.key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)
        except Exception:  # the session is closing
            pass


def install_signal_handlers(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set ``stop``; the service loop then leaves its ``with`` block,
    which undeclares everything and closes the session (no hang at exit)."""

    def handler(signum, frame):
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def run_entry(main: Callable[..., int], build: Callable[[argparse.Namespace], tuple],
              parser: argparse.ArgumentParser, argv=None) -> int:
    """Parse, set up logging and signals, call ``main(config, opt, stop)``."""
    args = parser.parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level.upper()),
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    stop = threading.Event()
    install_signal_handlers(stop)
    cfg = build(args)
    return main(cfg, zenoh_options(args), stop)


def base_parser(prog: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=description)
    add_zenoh_args(p)
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    return p


def fetch_calibration(svc: Service, timeout: float):
    """Query the camera's calibration until it answers (or ``timeout`` / stop)."""
    end = time.monotonic() + timeout
    while not svc.stop.is_set() and time.monotonic() < end:
        for rep in svc.session.get(svc.keys.calibration, timeout=1.0):
            if rep.ok is not None:
                try:
                    return CalibrationMsg.decode(rep.ok.payload.to_bytes()).to_camera()
                except Exception as exc:
                    svc.counters.inc("malformed_calibration")
                    log.warning("%s: bad calibration reply: %s", svc.name, exc)
        svc.stop.wait(0.2)
    return None
