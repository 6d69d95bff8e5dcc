"""The ``dds`` transport: episervo as a ROS 2 node, through rclpy (any RMW it has; the
``ros2`` extra brings Fast DDS). The only module of the project that imports rclpy, and only
when a ``dds`` transport is made: without rclpy that is one
:class:`~episervo.errors.Ros2Unavailable` line saying what to install.

The node has a context and an executor of its own, spun on a thread of its own, so it
neither needs nor disturbs a global ``rclpy.init``. Subscriptions are raw (the callback gets
the CDR bytes, decoded by :mod:`episervo.ros2.cdr` as the bridge transport's are) and
publishers publish serialized bytes. QoS: :data:`~episervo.ros2.transport.RELIABLE` or
:data:`~episervo.ros2.transport.SENSOR_DATA`, volatile. An incompatible-QoS event (a peer
whose QoS cannot match ours: its messages would never arrive, our commands never reach it)
is counted, said in one line naming the peer and both QoS, and kept in :meth:`problems`
while a peer of that QoS is on the topic.
"""

from __future__ import annotations

import importlib
import os
import threading
import time
from typing import Any, Callable

from ..errors import ConfigError, Ros2Unavailable
from .cdr import full_name
from .transport import RELIABLE, OnMessage, Qos, Ros2Transport


def _import_rclpy():
    try:
        import rclpy
        import rclpy.duration
        import rclpy.event_handler
        import rclpy.executors
        import rclpy.qos
    except ImportError as exc:
        raise Ros2Unavailable(f"cannot import rclpy: {exc}") from None
    return rclpy


def ros_class(typename: str) -> type:
    """The rclpy message class of ``typename`` (``geometry_msgs/msg/Twist``)."""
    pkg, _, name = full_name(typename).split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except ImportError as exc:
        raise Ros2Unavailable(f"cannot import the ROS 2 messages of {pkg}: {exc}") from None
    except AttributeError:
        raise ConfigError(f"{pkg} has no message {name}") from None


def _node_name(name: str) -> str:
    """A valid ROS 2 node name from ours (``episervo-base`` -> ``episervo_base``)."""
    out = "".join(c if c.isalnum() or c == "_" else "_" for c in name)
    return out if out and not out[0].isdigit() else "n_" + out


def describe(profile: Any) -> str:
    """An rclpy QoS profile in words (``reliable, volatile``)."""
    rel = getattr(profile.reliability, "name", str(profile.reliability)).lower()
    dur = getattr(profile.durability, "name", str(profile.durability)).lower()
    return f"{rel.replace('_', ' ')}, {dur.replace('_', ' ')}"


class DdsTransport(Ros2Transport):
    """An rclpy node called ``name`` in ``namespace`` (see the module docstring)."""

    kind = "dds"

    def __init__(self, namespace: str = "", name: str = "episervo"):
        super().__init__(namespace, name)
        rclpy = _import_rclpy()
        domain = os.environ.get("ROS_DOMAIN_ID", "").strip()
        if domain and not (domain.isdigit() and int(domain) <= 232):  # Fast DDS would exit
            raise ConfigError(f"ROS_DOMAIN_ID must be a whole number 0-232, got {domain!r}")
        self._rclpy = rclpy
        self._ctx = rclpy.context.Context()
        try:
            rclpy.init(args=[], context=self._ctx)
            self.node = rclpy.create_node(
                _node_name(name), namespace="/" + self.namespace, context=self._ctx
            )
            self._executor = rclpy.executors.SingleThreadedExecutor(context=self._ctx)
            self._executor.add_node(self.node)
        except Exception as exc:  # e.g. a namespace ROS 2 refuses, ROS_DOMAIN_ID out of range
            rclpy.try_shutdown(context=self._ctx)
            first = (str(exc).splitlines() or [type(exc).__name__])[0].rstrip(":")
            raise ConfigError(f"cannot start the ROS 2 node {name!r}: {first}") from None
        #: our topics: (we publish, our QoS); those with a peer of incompatible QoS
        self._endpoints: dict[str, tuple[bool, Qos]] = {}
        self._suspect: set[str] = set()
        self._policies: dict[str, str] = {}  # the policy the last event named
        self._checked = 0.0
        self._pubs: list[Any] = []
        self._closed = False
        self._spin = threading.Thread(target=self._spin_until_closed, name=f"{name}-rclpy")
        self._spin.daemon = True
        self._spin.start()

    def _spin_until_closed(self) -> None:
        try:
            self._executor.spin()
        except Exception as exc:  # the context shut down under it (close), or a bug
            if not self._closed:
                self.counters.warn(self.name, "spin_errors", "rclpy executor ended: %s", exc)

    def _profile(self, qos: Qos) -> Any:
        q = self._rclpy.qos
        return q.QoSProfile(
            reliability=q.ReliabilityPolicy.RELIABLE
            if qos.reliable
            else q.ReliabilityPolicy.BEST_EFFORT,
            history=q.HistoryPolicy.KEEP_LAST,
            depth=qos.depth,
            durability=q.DurabilityPolicy.VOLATILE,
        )

    def _incompatible_peers(self, topic: str) -> list[str]:
        """The peers on ``topic`` whose reliability or durability cannot match ours (what
        we set; a deadline or liveliness mismatch shows in the event only), each as
        ``/ns/node (reliable, transient local)``."""
        publish, qos = self._endpoints[topic]
        q, node = self._rclpy.qos, self.node
        get = node.get_subscriptions_info_by_topic if publish else node.get_publishers_info_by_topic
        me = (node.get_name(), node.get_namespace())
        out = []
        for info in get(topic):
            if (info.node_name, info.node_namespace) == me:
                continue
            p = info.qos_profile
            if publish:  # a subscriber asking for more than we offer
                bad = (p.reliability == q.ReliabilityPolicy.RELIABLE and not qos.reliable) or (
                    p.durability == q.DurabilityPolicy.TRANSIENT_LOCAL
                )
            else:  # a publisher offering less than we ask for
                bad = qos.reliable and p.reliability == q.ReliabilityPolicy.BEST_EFFORT
            if bad:
                ns, who = info.node_namespace.rstrip("/"), info.node_name
                who = "a peer" if "_UNKNOWN_" in who else f"{ns}/{who}"  # not known yet
                out.append(f"{who} ({describe(p)})")
        return sorted(out)

    def _check(self, topic: str, policy: str = "") -> None:
        """Say whether a peer on ``topic`` has a QoS ours cannot match (after an event,
        ``policy`` names the policy it reported: a problem even before the graph shows it)."""
        publish, qos = self._endpoints[topic]
        event = bool(policy)
        policy = self._policies[topic] = policy or self._policies.get(topic, "")
        try:
            peers = self._incompatible_peers(topic)
        except Exception:  # the graph cannot be read now (closing): keep what was said
            return
        if not peers and not event:
            self._suspect.discard(topic)
            self._set_problem(topic, None)
            return
        what = "nothing we publish reaches" if publish else "no message reaches us from"
        self._set_problem(
            topic,
            f"{what} {', '.join(peers) or 'a peer'} on {topic}: QoS incompatible"
            f"{f' ({policy})' if policy else ''}, ours {describe(self._profile(qos))}",
            "qos_incompatible",
        )

    def _on_incompatible(self, topic: str) -> Callable:
        def on_event(info) -> None:
            with self._lock:
                self._suspect.add(topic)
            self._check(topic, self._rclpy.qos.qos_policy_name_from_kind(info.last_policy_kind))

        return on_event

    def problems(self) -> list[str]:
        """A peer of incompatible QoS is looked for again every half second: the problem
        ends when no peer on that topic has a QoS ours cannot match."""
        now = time.monotonic()
        with self._lock:
            due = sorted(self._suspect) if now - self._checked > 0.5 else []
            if due:
                self._checked = now
        for topic in due:
            self._check(topic)
        return super().problems()

    def publisher(self, topic: str, typename: str, qos: Qos = RELIABLE) -> Callable[[bytes], None]:
        name = self.resolve(topic)
        self._endpoints[name] = (True, qos)
        ev = self._rclpy.event_handler.PublisherEventCallbacks(
            incompatible_qos=self._on_incompatible(name)
        )
        pub = self.node.create_publisher(
            ros_class(typename), name, self._profile(qos), event_callbacks=ev
        )
        self._pubs.append(pub)
        counter = "published_" + name

        def put(data: bytes) -> None:
            pub.publish(bytes(data))
            self.counters.inc(counter)

        return put

    def subscribe(
        self, topic: str, typename: str, on_message: OnMessage, qos: Qos = RELIABLE
    ) -> None:
        name = self.resolve(topic)
        self._endpoints[name] = (False, qos)
        ev = self._rclpy.event_handler.SubscriptionEventCallbacks(
            incompatible_qos=self._on_incompatible(name)
        )
        counter = "received_" + name

        def cb(data: bytes) -> None:
            t = time.time_ns()
            self.counters.inc(counter)
            on_message(data, t)

        self.node.create_subscription(
            ros_class(typename), name, cb, self._profile(qos), event_callbacks=ev, raw=True
        )

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            wait = self._rclpy.duration.Duration(seconds=0.2)
            for pub in self._pubs:  # the last command (the base's zero) delivered, if it can be
                pub.wait_for_all_acked(wait)
            self._executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self._ctx)
            self._spin.join(2.0)
