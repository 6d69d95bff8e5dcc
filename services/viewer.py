"""Viewer node: the robot live in Foxglove (``episervo view``).

Serves Foxglove's WebSocket protocol (through the Foxglove SDK) with the channels of
:mod:`episervo.foxglove.scene`: the current image with its features, bi-conics and epipoles,
the robot's transforms, path and scene, and plot channels for xi, s, the phase, the command
and the tracker. Open Foxglove, "Open connection", ``ws://HOST:PORT``.

Cost on the robot's computer: plots and transforms go out as they arrive; images, their
annotations and the scene at most ``--rate`` times a second (JPEG encoding and the bi-conics
are the expensive part), and nothing is encoded while no client is subscribed to images.

The server listens on loopback by default. Foxglove's protocol has no authentication: to
serve another host, give ``--host`` with ``--tls-cert``/``--tls-key`` (a deployment's
certificates) or reach it through an SSH tunnel.
"""

from __future__ import annotations

import ipaddress
import logging
import threading
import time

import foxglove
from foxglove.websocket import ServerListener
from foxglove import messages as fg

from episervo.cli.args import positive_arg
from episervo.errors import ConfigError
from episervo.foxglove.scene import PLOT_SCHEMAS, SceneBuilder, ViewOptions
from episervo.foxglove.sink import ChannelSink
from episervo.messages import (
    CalibrationMsg,
    ControllerStateMsg,
    ImageMsg,
    MatchesMsg,
    OdometryMsg,
    PoseMsg,
    TwistMsg,
)
from episervo.runtime import Node, node_parser, run_node

log = logging.getLogger("episervo")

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


def check_serving(host: str, tls_cert: bytes | None, tls_key: bytes | None) -> None:
    """Both TLS files or neither; a warning when serving beyond loopback without TLS."""
    if (tls_cert is None) != (tls_key is None):
        raise ConfigError("give both --tls-cert and --tls-key, or neither")
    if not _is_loopback(host) and tls_cert is None:
        log.warning(
            "viewer: serving %s without TLS: anyone who reaches it sees the robot's "
            "images (give --tls-cert/--tls-key)",
            host,
        )


def serve_view(scene: SceneBuilder, host: str, port: int, listener, tls):
    """The view's channels (declared at once, so clients see them before data flows) in a
    new SDK context, and its WebSocket server (a taken port is a ConfigError)."""
    ctx = foxglove.Context()
    sink = ChannelSink(ctx, lambda topic: PLOT_SCHEMAS[topic.rsplit("/", 1)[-1]])
    for name, cls in TYPED.items():
        sink.declare(scene.topic(name), cls)
    for name in PLOT_SCHEMAS:
        sink.declare(scene.topic(name), dict)
    try:
        server = foxglove.start_server(
            name=f"episervo {scene.robot}",
            host=host,
            port=port,
            context=ctx,
            server_listener=listener,
            tls_cert=tls[0],
            tls_key=tls[1],
        )
    except Exception as exc:  # the SDK raises its own error type for a taken port
        raise ConfigError(
            f"cannot serve Foxglove on {host}:{port}: {exc} "
            "(another viewer? give --port 0 for any free port)"
        ) from None
    return sink, server


class _Clients(ServerListener):
    """Counts subscriptions per topic, so the view encodes images only while someone looks."""

    def __init__(self):
        self.lock = threading.Lock()
        self.by_topic: dict[str, int] = {}
        self.connected = 0

    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.by_topic[channel.topic] = self.by_topic.get(channel.topic, 0) + 1

    def on_unsubscribe(self, client, channel) -> None:
        with self.lock:
            self.by_topic[channel.topic] = max(0, self.by_topic.get(channel.topic, 0) - 1)

    def watched(self, topic: str) -> bool:
        with self.lock:
            return self.by_topic.get(topic, 0) > 0


class ViewerNode(Node):
    """host/port: where the WebSocket server listens (port 0: any free port; a taken port is
    an error). rate_hz: images, annotations and scene per second at most."""

    def __init__(
        self,
        opt,
        stop=None,
        *,
        host: str = "127.0.0.1",
        port: int = 8765,
        rate_hz: float = 10.0,
        options: ViewOptions | None = None,
        name: str = "viewer",
        tls_cert: bytes | None = None,
        tls_key: bytes | None = None,
    ):
        super().__init__(name, opt, stop)
        check_serving(host, tls_cert, tls_key)
        self.host, self.port, self.period = host, port, 1.0 / rate_hz
        self.tls = (tls_cert, tls_key)
        self.scene = SceneBuilder(opt.robot, options or ViewOptions(jpeg_quality=75))
        self.lock = threading.Lock()  # around the scene builder and the sink
        self.clients = _Clients()
        self.server = None
        self.t_scene = 0.0
        self.topic_image = self.scene.topic("camera/image")
        self.topic_annotations = self.scene.topic("camera/annotations")

    # ---------------------------------------------------------------- setup
    def setup(self) -> None:
        self.sink, self.server = serve_view(
            self.scene, self.host, self.port, self.clients, self.tls
        )
        self.port = self.server.port
        k = self.keys
        self.subscribe(k.calibration, CalibrationMsg, self._locked(self.scene.calibration))
        self.subscribe(k.matches, MatchesMsg, self._on_matches)
        self.subscribe(k.state, ControllerStateMsg, self._locked(self.scene.state))
        self.subscribe(k.cmd_vel, TwistMsg, self._locked(self.scene.command))
        self.subscribe(k.odom, OdometryMsg, self._locked(self.scene.odometry))
        self.subscribe(k.pose, PoseMsg, self._locked(self.scene.true_pose))
        self.subscribe(k.desired, ImageMsg, self._on_desired, max_bytes=ImageMsg.MAX_BYTES)
        self.images = self.latest(k.image, ImageMsg)
        self.matches: MatchesMsg | None = None
        self._thread(self._ask_once, "ask-calibration")
        self._thread(self._frames, "frames")
        scheme = "wss" if self.tls[0] else "ws"
        self.url = f"{scheme}://{self.host}:{self.port}"
        log.info("viewer: Foxglove WebSocket on %s (in Foxglove: Open connection)", self.url)

    def _locked(self, fn):
        def handler(msg) -> None:
            with self.lock:
                self.sink.log(fn(msg), time.time_ns())
            self.counters.inc("sent_plots")

        return handler

    def _ask_once(self) -> None:
        """The calibration and the desired image were published before the view started:
        ask for them (both answer queries)."""
        k = self.keys
        if (cal := self.query_message(k.calibration, CalibrationMsg, 2.0)) is not None:
            self._locked(self.scene.calibration)(cal)
        if (desired := self.query_message(k.desired, ImageMsg, 2.0)) is not None:
            self._on_desired(desired)

    def _on_desired(self, msg: ImageMsg) -> None:
        with self.lock:
            self.sink.log(self.scene.image(msg, name="tracker/desired"), time.time_ns())
        self.counters.inc("sent_desired")

    def _on_matches(self, msg: MatchesMsg) -> None:
        with self.lock:
            self.sink.log(self.scene.matches_msg(msg), time.time_ns())
            self.matches = msg

    # ---------------------------------------------------------------- images
    def _frames(self) -> None:
        """Images at most ``rate`` a second, each with the annotations of its own tracker
        frame when they have come (else the newest), and the scene once a second."""
        t_next = 0.0
        while not self.stop.is_set():
            img = self.images.recv()
            if img is None:
                return
            now = time.monotonic()
            if now < t_next:
                self.counters.inc("images_passed_over")
                continue
            t_next = now + self.period
            watched = self.clients.watched
            if not watched(self.topic_image) and not watched(self.topic_annotations):
                self.counters.inc("images_unwatched")
                continue
            with self.lock:
                out = self.scene.image(img)
                if self.matches is not None:
                    out += self.scene.annotations(self.matches)
                if now - self.t_scene >= 1.0 and self.scene.odom is not None:
                    out += self.scene.scene(self.scene.odom.stamp)
                    self.t_scene = now
                self.sink.log(out, time.time_ns())
            self.counters.inc("sent_images")

    def status(self) -> dict:
        with self.clients.lock:
            watched = {t: n for t, n in self.clients.by_topic.items() if n}
        return {"url": getattr(self, "url", None), "port": self.port, "subscriptions": watched}

    def __exit__(self, *exc) -> None:
        try:
            super().__exit__(*exc)
        finally:
            if self.server is not None:
                self.server.stop()
                self.server = None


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
        help="images, annotations and scene per second at most (default 10)",
    )
    p.add_argument("--jpeg-quality", type=int, default=75, metavar="Q", help="1-100")
    p.add_argument("--conics", type=int, default=24, metavar="N", help="bi-conics drawn")
    p.add_argument("--tls-cert", default=None, metavar="PEM", help="serve wss:// with this")
    p.add_argument("--tls-key", default=None, metavar="PEM")
    p.add_argument("--name", default="viewer", help="node name (status key)")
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
    try:
        options = ViewOptions(jpeg_quality=a.jpeg_quality, max_conics=a.conics)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return ViewerNode(
        opt,
        stop,
        host=a.host,
        port=a.port,
        rate_hz=a.rate,
        options=options,
        name=a.name,
        tls_cert=_read(a.tls_cert, "--tls-cert"),
        tls_key=_read(a.tls_key, "--tls-key"),
    )


def entry(argv=None) -> int:
    return run_node(make, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
