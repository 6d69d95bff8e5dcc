"""How the ROS 2 drivers reach a ROS 2 robot: a :class:`Ros2Transport` carries CDR bytes
(:mod:`episervo.ros2.cdr`, 4-byte header included) on ROS 2 topics, either through rclpy as
a ROS 2 node (``dds``, :mod:`.dds`) or straight on the Zenoh keys zenoh-bridge-ros2dds uses
(``zenoh-bridge``, :mod:`.bridge`). Both carry the same bytes, so a driver does not know
which one it has.

Topic names are ROS 2's: relative ones (``cmd_vel``) are put in the transport's namespace
(``/bot1/cmd_vel``), absolute ones (``/cmd_vel``) are taken as they are (:func:`resolve`).
"""

from __future__ import annotations

import abc
import logging
import threading
from dataclasses import dataclass
from typing import Callable

from ..errors import ConfigError
from ..runtime.counters import Counters

log = logging.getLogger("episervo")

#: the transports by name (the ``--transport`` flag of the ROS 2 nodes)
TRANSPORTS = ("dds", "zenoh-bridge")

#: ``on_message(cdr_bytes, receive_time_ns)``, on a transport's thread: it must be short
OnMessage = Callable[[bytes, int], None]


@dataclass(frozen=True)
class Qos:
    """The QoS of a topic, as ROS 2 drivers expect it: ``reliable`` (else best effort),
    ``depth`` (keep-last history), volatile durability."""

    name: str
    reliable: bool
    depth: int


#: commands and odometry: reliable, keep the last 10 (what ROS 2 base drivers subscribe with)
RELIABLE = Qos("reliable", True, 10)
#: images: ROS 2's sensor-data profile (best effort, keep the last 5)
SENSOR_DATA = Qos("sensor-data", False, 5)


def resolve(topic: str, namespace: str) -> str:
    """The absolute ROS 2 name of ``topic`` in ``namespace`` (``cmd_vel``, ``bot1`` ->
    ``/bot1/cmd_vel``; ``/cmd_vel`` stays; ``~`` is not taken)."""
    t = topic.strip()
    if not t or "~" in t or "//" in t or t.endswith("/") or " " in t:
        raise ConfigError(f"not a ROS 2 topic name: {topic!r}")
    if t.startswith("/"):
        return t
    ns = namespace.strip("/")
    return f"/{ns}/{t}" if ns else f"/{t}"


class Ros2Transport(abc.ABC):
    """Publishers and subscriptions of CDR bytes on ROS 2 topics.

    ``counters``: what it sent and received (``published_<topic>``, ``received_<topic>``) and
    what went wrong; :meth:`problems` says, one line each, what stops messages getting
    through now (e.g. an incompatible QoS); :meth:`close` ends it (idempotent)."""

    kind: str = ""

    def __init__(self, namespace: str = "", name: str = "episervo"):
        self.namespace, self.name = namespace.strip("/"), name
        self.counters = Counters()
        self._lock = threading.Lock()
        #: topic -> why nothing gets through it now (cleared when that ends)
        self._problems: dict[str, str] = {}

    def resolve(self, topic: str) -> str:
        return resolve(topic, self.namespace)

    def address(self, topic: str) -> str:
        """Where ``topic``'s messages travel: its ROS 2 name (a bridge: its Zenoh key)."""
        return self.resolve(topic)

    def where(self, topic: str) -> str:
        """``topic`` in words, for a line of the log: ``topic /bot1/odom``."""
        return f"topic {self.address(topic)}"

    @abc.abstractmethod
    def publisher(self, topic: str, typename: str, qos: Qos = RELIABLE) -> Callable[[bytes], None]:
        """A function publishing CDR bytes of ``typename`` on ``topic``."""

    @abc.abstractmethod
    def subscribe(
        self, topic: str, typename: str, on_message: OnMessage, qos: Qos = RELIABLE
    ) -> None:
        """Call ``on_message(cdr_bytes, receive_time_ns)`` for each message on ``topic``."""

    def problems(self) -> list[str]:
        """What stops messages getting through now, one line each (empty: nothing known)."""
        with self._lock:
            return list(self._problems.values())

    def status(self) -> dict:
        """For the node's status: the transport, its namespace, counters and problems."""
        return {
            "transport": self.kind,
            "namespace": self.namespace,
            "counters": self.counters.snapshot(),
            "problems": self.problems(),
        }

    def _set_problem(self, topic: str, why: str | None, counter: str = "") -> None:
        """Say (once, logged and counted in ``counter``) that ``topic`` has a problem, or
        (``why`` None) that it has none any more."""
        with self._lock:
            before = self._problems.get(topic)
            if why is None:
                self._problems.pop(topic, None)
            else:
                self._problems[topic] = why
        if why is not None and before is None:
            self.counters.warn(self.name, counter or "problems", "%s", why)
        elif why is not None and why != before:  # the same problem, better said
            log.warning("%s: %s", self.name, why)
        elif why is None and before is not None:
            log.warning("%s: %s: resolved", self.name, topic)

    def close(self) -> None:
        """Release the transport (its node or session)."""

    def __enter__(self) -> "Ros2Transport":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_transport(
    kind: str,
    *,
    namespace: str = "",
    name: str = "episervo",
    bridge_connect: tuple[str, ...] = (),
    robot: str = "sim",
) -> Ros2Transport:
    """The transport called ``kind`` (:data:`TRANSPORTS`). ``dds``: an rclpy node called
    ``name`` in ``namespace`` (:class:`~episervo.errors.Ros2Unavailable` without rclpy);
    ``zenoh-bridge``: a Zenoh session of its own connected to ``bridge_connect``, keys in
    ``namespace`` (``robot``: the episervo robot, for that session's own keys)."""
    if kind == "dds":
        from .dds import DdsTransport

        return DdsTransport(namespace=namespace, name=name)
    if kind == "zenoh-bridge":
        from .bridge import BridgeTransport

        return BridgeTransport(namespace=namespace, name=name, connect=bridge_connect, robot=robot)
    raise ConfigError(f"ROS 2 transport must be one of {', '.join(TRANSPORTS)}, got {kind!r}")


def add_transport_args(p) -> None:
    """The flags both ROS 2 nodes share: --transport, --ros-namespace, --bridge-connect."""
    g = p.add_argument_group("ROS 2")
    g.add_argument(
        "--transport",
        choices=TRANSPORTS,
        default="dds",
        help="dds: a ROS 2 node through rclpy (pip install 'episervo[ros2]'); zenoh-bridge: "
        "the keys of zenoh-bridge-ros2dds, no ROS needed (default dds)",
    )
    g.add_argument(
        "--ros-namespace",
        default="",
        metavar="NS",
        help="dds: the node's namespace, relative topics are in it (/NS/cmd_vel); "
        "zenoh-bridge: the bridge's namespace, which prefixes every key (NS/cmd_vel)",
    )
    g.add_argument(
        "--bridge-connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="zenoh-bridge: the Zenoh router the bridge is on (repeatable; default the "
        "node's own --connect, the launch's router)",
    )


def transport_of(args, opt, name: str) -> Ros2Transport:
    """The transport the flags of :func:`add_transport_args` ask for (``opt``: the node's
    Zenoh options, whose endpoints the bridge's default to)."""
    from ..runtime.options import DEFAULT_ROUTER

    connect = tuple(args.bridge_connect or opt.connect or (DEFAULT_ROUTER,))
    return make_transport(
        args.transport,
        namespace=args.ros_namespace,
        name=name,
        bridge_connect=connect,
        robot=opt.robot,
    )
