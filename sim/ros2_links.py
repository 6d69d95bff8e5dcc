"""The two ways the simulated ROS 2 robot (:mod:`episervo_sim.ros2_robot`) talks: as a plain
rclpy node over DDS, or as zenoh-bridge-ros2dds would carry it, with no DDS at all (rclpy's
CDR bytes on Zenoh keys). Both give ``publisher(topic, cls, sensor) -> publish(msg)``,
``subscribe(topic, cls, callback(msg))``, ``name(topic)``, ``now()`` (a
``builtin_interfaces/Time`` of the real clock), ``spin(stop)`` and ``close()``. Like the
robot, this shares nothing with episervo's drivers."""

from __future__ import annotations

import threading
from typing import Callable


class DdsLink:
    """A plain rclpy node named ``sim_robot`` in ``namespace``: publishers and the cmd_vel
    subscription, with the QoS ROS drivers use (reliable, depth 10; images: sensor data)."""

    def __init__(self, namespace: str):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.rclpy = rclpy
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # ours set the stop event
        self.node = rclpy.create_node("sim_robot", namespace=namespace)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def name(self, topic: str) -> str:
        return self.node.resolve_topic_name(topic)

    def now(self):
        return self.node.get_clock().now().to_msg()

    def publisher(self, topic: str, cls, sensor: bool = False) -> Callable:
        from rclpy.qos import QoSProfile, qos_profile_sensor_data

        qos = qos_profile_sensor_data if sensor else QoSProfile(depth=10)
        return self.node.create_publisher(cls, topic, qos).publish

    def subscribe(self, topic: str, cls, callback: Callable) -> None:
        self.node.create_subscription(cls, topic, callback, 10)

    def spin(self, stop: threading.Event) -> None:
        while not stop.is_set():
            self.executor.spin_once(timeout_sec=0.1)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown()


class BridgeLink:
    """What zenoh-bridge-ros2dds puts on Zenoh for a ROS 2 robot, without DDS: each topic's
    CDR bytes from ``rclpy.serialization`` on the key ``<namespace>/<topic>``. A peer
    listening on ``listen``, or a client of the router at ``connect``."""

    def __init__(self, namespace: str, listen: str | None, connect: str | None):
        import json

        import zenoh

        self.zenoh, self.namespace = zenoh, namespace.strip("/")
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("client" if connect else "peer"))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps([connect]))
            conf.insert_json5("connect/timeout_ms", "10000")
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps([listen]))
        self.session = zenoh.open(conf)
        self.undecodable = 0

    def name(self, topic: str) -> str:
        return "/".join(p for p in (self.namespace, topic.strip("/")) if p)

    def now(self):
        from rclpy.clock import Clock

        return Clock().now().to_msg()  # the system clock, as a node's by default

    def publisher(self, topic: str, cls, sensor: bool = False) -> Callable:
        from rclpy.serialization import serialize_message

        cc = self.zenoh.CongestionControl
        pub = self.session.declare_publisher(
            self.name(topic), congestion_control=cc.DROP if sensor else cc.BLOCK
        )
        return lambda msg: pub.put(serialize_message(msg))

    def subscribe(self, topic: str, cls, callback: Callable) -> None:
        from rclpy.serialization import deserialize_message

        def on_sample(sample) -> None:
            try:
                msg = deserialize_message(sample.payload.to_bytes(), cls)
            except Exception as exc:  # not a CDR message of that type
                self.undecodable += 1
                if self.undecodable == 1:
                    print(f"sim_robot: {topic}: undecodable message ({exc})", flush=True)
                return
            callback(msg)

        self._sub = self.session.declare_subscriber(self.name(topic), on_sample)

    def spin(self, stop: threading.Event) -> None:
        # a timed wait: Linux may hand SIGTERM to one of Zenoh's threads, and the Python
        # handler (which sets stop) only runs once the main thread runs Python code again
        while not stop.wait(0.1):
            pass

    def close(self) -> None:
        self.session.close()
