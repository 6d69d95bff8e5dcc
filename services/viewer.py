"""Viewer node: the robot live in Foxglove (``episervo view``).

Serves Foxglove's WebSocket protocol (through the Foxglove SDK) with the channels of
:mod:`episervo.foxglove.scene`: the current image with its features, bi-conics and epipoles,
the robot's transforms, path and scene, and plot channels for xi, s, the phase, the command
and the tracker. Open Foxglove, "Open connection", ``ws://HOST:PORT``.

Cost on the robot's computer: plots and transforms go out as they arrive; images, each with
the annotations of its own tracker frame, at most ``--rate`` times a second (JPEG encoding and
the bi-conics are the expensive part), and nothing is encoded while no client is subscribed
to images; the scene once a second while watched.

The server listens on loopback by default. Foxglove's protocol authenticates no client:
another host is served only with ``--allow-remote`` (and ``--tls-cert``/``--tls-key`` to
encrypt); an SSH tunnel is the better way.
"""

from __future__ import annotations

import ipaddress
import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import foxglove
from foxglove.websocket import ServerListener
from foxglove import messages as fg

from episervo.argtypes import positive_arg
from episervo.errors import ConfigError
from episervo.foxglove.scene import (
    FEEDS,
    PLOT_SCHEMAS,
    SCENE_PERIOD_S,
    SceneBuilder,
    ViewOptions,
    plot_schema,
)
from episervo.foxglove.sink import ChannelSink
from episervo.messages import CalibrationMsg, ImageMsg, MatchesMsg
from episervo.route.folder import key_poses
from episervo.runtime import Node, node_parser, run_node

log = logging.getLogger("episervo")

#: images kept while their tracker frame is awaited (the tracker answers within a few)
RECENT_IMAGES = 30

#: the typed channels the view declares at start (clients see them before data flows)
TYPED = {
    "camera/image": fg.CompressedImage,
    "camera/annotations": fg.ImageAnnotations,
    "tracker/desired": fg.CompressedImage,
    "tf": fg.FrameTransforms,
    "scene": fg.SceneUpdate,
}


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def check_serving(
    host: str, tls_cert: bytes | None, tls_key: bytes | None, allow_remote: bool
) -> None:
    """Both TLS files or neither. Beyond loopback only with ``allow_remote``, and then a
    warning: Foxglove's protocol authenticates no client (TLS encrypts, and checks no client
    certificate), so whoever reaches the port sees the robot's images."""
    if (tls_cert is None) != (tls_key is None):
        raise ConfigError("give both --tls-cert and --tls-key, or neither")
    if _is_loopback(host):
        return
    if not allow_remote:
        raise ConfigError(
            f"--host {host} serves the robot's images to anyone who reaches it: Foxglove's "
            "protocol authenticates no client. Use an SSH tunnel (ssh -L 8765:127.0.0.1:8765), "
            "or give --allow-remote"
        )
    log.warning(
        "viewer: serving %s to any client that reaches it (no authentication%s)",
        host,
        "; TLS encrypts" if tls_cert else ", no encryption: give --tls-cert/--tls-key",
    )


def serve_view(scene: SceneBuilder, o: "ViewerOptions", listener):
    """The view's channels (declared at once, so clients see them before data flows) in a
    new SDK context, and its WebSocket server on ``o.host``, ``o.port`` (a taken port is a
    ConfigError)."""
    ctx = foxglove.Context()
    sink = ChannelSink(ctx, plot_schema)
    for name, cls in TYPED.items():
        sink.declare(scene.topic(name), cls)
    for name in PLOT_SCHEMAS:
        sink.declare(scene.topic(name), dict)
    try:
        server = foxglove.start_server(
            name=f"episervo {scene.robot}",
            host=o.host,
            port=o.port,
            context=ctx,
            server_listener=listener,
            tls_cert=o.tls_cert,
            tls_key=o.tls_key,
        )
    except Exception as exc:  # the SDK raises its own error type for a taken port
        raise ConfigError(
            f"cannot serve Foxglove on {o.host}:{o.port}: {exc} "
            "(another viewer? give --port 0 for any free port)"
        ) from None
    return sink, server


def announce(node) -> None:
    """Where the view is served, and a warning while no router answers (it fills later)."""
    log.info("viewer: Foxglove WebSocket on %s (in Foxglove: Open connection)", node.url)
    if not node.wait_router(2.0):
        where = ", ".join(node.opt.connect) or node.opt.config
        log.warning("viewer: no router at %s yet; the view fills once it comes", where)


class Pairing:
    """Images wait (the last :data:`RECENT_IMAGES`) for the tracker frame of the same
    ``seq``, so the annotations are drawn on the image they were measured in."""

    def __init__(self):
        self.recent: OrderedDict[int, ImageMsg] = OrderedDict()

    def choose(self, img: ImageMsg, m: MatchesMsg | None, matches_age_s: float):
        """(image, its tracker frame) to show; (newest image, None) without a tracker (no
        frame for a second); None while the pair is not complete yet."""
        self.recent[img.seq] = img
        while len(self.recent) > RECENT_IMAGES:
            self.recent.popitem(last=False)
        if m is None or matches_age_s >= 1.0:
            return img, None
        if m.seq in self.recent:
            return self.recent[m.seq], m
        return None


class _Clients(ServerListener):
    """Counts subscriptions per topic, so the view encodes images only while someone looks,
    and notes new subscribers (who get the desired image again)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.by_topic: dict[str, int] = {}
        self.new: set[str] = set()

    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.by_topic[channel.topic] = self.by_topic.get(channel.topic, 0) + 1
            self.new.add(channel.topic)

    def status(self) -> dict:
        with self.lock:
            return {"subscriptions": {t: n for t, n in self.by_topic.items() if n}}

    def take_new_subscriber(self, topic: str) -> bool:
        with self.lock:
            if topic in self.new:
                self.new.discard(topic)
                return True
            return False

    def on_unsubscribe(self, client, channel) -> None:
        with self.lock:
            self.by_topic[channel.topic] = max(0, self.by_topic.get(channel.topic, 0) - 1)

    def watched(self, *topics: str) -> bool:
        with self.lock:
            return any(self.by_topic.get(t, 0) > 0 for t in topics)


@dataclass(frozen=True, kw_only=True)
class ViewerOptions:
    """What a viewer runs with (its entry function builds it from the command line).

    host, port: where to serve (port 0: any free one; a taken one is an error). rate_hz:
    images a second at most. view: what the scene shows and how images are encoded.
    tls_cert, tls_key: PEM contents, to serve wss://. allow_remote: serve a host beyond
    loopback (see :func:`check_serving`)."""

    host: str = "127.0.0.1"
    port: int = 8765
    rate_hz: float = 10.0
    view: ViewOptions = field(default_factory=lambda: ViewOptions(jpeg_quality=75))
    name: str = "viewer"
    tls_cert: bytes | None = None
    tls_key: bytes | None = None
    allow_remote: bool = False

    def __post_init__(self) -> None:
        check_serving(self.host, self.tls_cert, self.tls_key, self.allow_remote)


class ViewerNode(Node):
    """The robot live in Foxglove (the module docstring); ``options``, or its fields by
    name."""

    def __init__(self, opt, stop=None, options: ViewerOptions | None = None, **fields):
        o = self.options = options or ViewerOptions(**fields)
        super().__init__(o.name, opt, stop)
        self.port, self.period = o.port, 1.0 / o.rate_hz
        self.scene = SceneBuilder(opt.robot, o.view)
        self.lock = threading.Lock()  # around the scene builder's state and the sink
        self.clients = _Clients()
        self.server, self.desired = None, None
        self.matches: MatchesMsg | None = None
        self.t_matches = 0.0  # monotonic time of the last tracker frame

    def setup(self) -> None:
        self.sink, self.server = serve_view(self.scene, self.options, self.clients)
        self.at_exit(self.server.stop)
        self.port = self.server.port
        for suffix, cls in FEEDS.items():
            self.subscribe(f"{self.keys.root}/{suffix}", cls, self._feeder(suffix))
        self.subscribe(self.keys.desired, ImageMsg, self._on_desired, max_bytes=ImageMsg.MAX_BYTES)
        self.images = self.latest(self.keys.image, ImageMsg)
        self._thread(self._ask_once, "ask-calibration")
        self._thread(self._frames, "frames")
        self.timer(SCENE_PERIOD_S, self._scene_tick, "scene")
        o = self.options
        self.url = f"{'wss' if o.tls_cert else 'ws'}://{o.host}:{self.port}"
        announce(self)

    def _feeder(self, suffix: str):
        def handler(msg) -> None:
            with self.lock:
                self.sink.log(self.scene.feed(suffix, msg), time.time_ns())
                if isinstance(msg, MatchesMsg):
                    self.matches, self.t_matches = msg, time.monotonic()
            self.counters.inc("sent_plots")

        return handler

    def _ask_once(self) -> None:
        """The calibration and the desired image were published before the view started:
        ask for them (both answer queries)."""
        self.ask(self.keys.calibration, CalibrationMsg, self._feeder("camera/calibration"), 2.0)
        self.ask(self.keys.desired, ImageMsg, self._on_desired, 2.0)

    def _on_desired(self, msg: ImageMsg | None) -> None:
        """A new desired image (None: send the one known again)."""
        msg = self.desired = msg or self.desired
        if msg is not None:
            out = self.scene.image(msg, name="tracker/desired")
            with self.lock:
                self.sink.log(out, time.time_ns())
            self.counters.inc("sent_desired")

    def _scene_tick(self) -> None:
        """Once a second: the scene, while someone watches it; the desired image again for
        a client that subscribed since (the server keeps no message for late clients)."""
        if self.clients.take_new_subscriber(self.scene.topic("tracker/desired")):
            self._on_desired(None)
        if self.clients.watched(self.scene.topic("scene")) and self.scene.odom is not None:
            with self.lock:
                self.sink.log(self.scene.scene(self.scene.odom.stamp), time.time_ns())

    def _frames(self) -> None:
        """Images at most ``rate`` a second, each with the annotations of its own tracker
        frame (the image waits in a short queue for them); without a tracker (no frame
        for a second) the images alone. Errors are counted and the view goes on."""
        pairs = Pairing()
        topics = (self.scene.topic("camera/image"), self.scene.topic("camera/annotations"))
        t_next, last_sent = 0.0, None
        while (img := self.images.recv()) is not None:
            now = time.monotonic()
            chosen = pairs.choose(img, self.matches, now - self.t_matches)
            if chosen is None:
                continue  # this image's tracker frame has not come yet
            pick, ann = chosen
            if pick.seq == last_sent or now < t_next:
                self.counters.inc("images_passed_over")
                continue
            if not self.clients.watched(*topics):
                self.counters.inc("images_unwatched")
                continue
            t_next, last_sent = now + self.period, pick.seq
            try:  # the encoding and the bi-conics outside the lock: handlers go on meanwhile
                out = self.scene.image(pick) + (self.scene.annotations(ann) if ann else [])
                with self.lock:
                    self.sink.log(out, time.time_ns())
            except Exception as exc:
                self.warn_counted("frame_errors", "cannot show frame %d: %s", pick.seq, exc)
                continue
            self.counters.inc("sent_images")

    def status(self) -> dict:
        return {"url": getattr(self, "url", None), "port": self.port, **self.clients.status()}


def parser():
    p = node_parser("episervo-view", "Serve the robot live to Foxglove (WebSocket protocol).")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default loopback)")
    p.add_argument(
        "--port", type=int, default=8765, help="WebSocket port (0: any free port; default 8765)"
    )
    p.add_argument(
        "--rate",
        type=positive_arg,
        default=10.0,
        metavar="HZ",
        help="images (each with its annotations) per second at most (default 10)",
    )
    p.add_argument("--jpeg-quality", type=int, default=75, metavar="Q", help="1-100")
    p.add_argument("--conics", type=int, default=24, metavar="N", help="bi-conics drawn")
    p.add_argument("--tls-cert", default=None, metavar="PEM", help="serve wss:// with this")
    p.add_argument("--tls-key", default=None, metavar="PEM")
    p.add_argument(
        "--allow-remote",
        action="store_true",
        help="serve a --host beyond loopback (no client is authenticated: prefer a tunnel)",
    )
    p.add_argument("--name", default="viewer", help="node name (status key)")
    p.add_argument(
        "--route",
        default=None,
        metavar="ROUTE",
        help="a route folder: its keys in the scene, the one being servoed to marked",
    )
    return p


def _read(path: str | None, what: str) -> bytes | None:
    if path is None:
        return None
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc.strerror}") from None


def make(a, opt, stop) -> ViewerNode:
    if not 0 <= a.port <= 65535:
        raise ConfigError(f"--port must be 0-65535, got {a.port}")
    keys = key_poses(a.route) if a.route else ()
    try:
        view = ViewOptions(jpeg_quality=a.jpeg_quality, max_conics=a.conics, route_keys=keys)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    options = ViewerOptions(
        host=a.host,
        port=a.port,
        rate_hz=a.rate,
        view=view,
        name=a.name,
        tls_cert=_read(a.tls_cert, "--tls-cert"),
        tls_key=_read(a.tls_key, "--tls-key"),
        allow_remote=a.allow_remote,
    )
    return ViewerNode(opt, stop, options)


def entry(argv=None) -> int:
    return run_node(make, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
