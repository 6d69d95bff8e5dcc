"""The ROS 2 side of the driver SDK (docs/ros2.md): a base and a camera that ROS 2 drivers
serve, over DDS (rclpy, imported only by the ``dds`` transport) or over the Zenoh keys of
zenoh-bridge-ros2dds (no ROS installed). ``cdr`` is the one CDR codec; ``transport``,
``dds`` and ``bridge`` carry its bytes; ``base`` and ``camera`` are the drivers.

Nothing of episervo's core imports this package; importing it imports neither rclpy nor
Zenoh.
"""
