"""The project's exception hierarchy: one root, specific subclasses carrying the offending
values."""

from __future__ import annotations

from typing import Any


class EpiservoError(Exception):
    """Root of every error raised by episervo on purpose. ``exit_status``: what a program
    that ends on it exits with (2: bad arguments or input; 1: the work could not be done)."""

    exit_status = 2


class InputError(EpiservoError, ValueError):
    """An argument has the wrong shape, type or value.

    Attributes: ``name`` of the argument, ``expected`` (text), ``got`` (the offending value or a
    description of it).
    """

    def __init__(self, name: str, expected: str, got: Any):
        self.name, self.expected, self.got = name, expected, got
        super().__init__(f"{name}: expected {expected}, got {got}")


class CalibrationError(EpiservoError, ValueError):
    """A calibration (mirror or intrinsics) is invalid or a calibration file cannot be read."""

    def __init__(self, message: str, source: str | None = None):
        self.source = source
        super().__init__(f"{source}: {message}" if source else message)


class ConfigError(EpiservoError, ValueError):
    """A configuration -- a file, a scenario, a command's or a node's options -- is missing,
    unreadable or holds a bad value. What a check of a configured value raises: a program
    exits 2 on it (a bare ValueError is a bug's: exit 70)."""

    def __init__(self, message: str, source: str | None = None, key: str | None = None):
        self.source, self.key = source, key
        where = ":".join(p for p in (source, key) if p)
        super().__init__(f"{where}: {message}" if where else message)


class RouterUnreachable(EpiservoError):
    """A node could not open its Zenoh session (no router at its endpoints)."""

    exit_status = 1

    def __init__(self, endpoints, detail: str):
        self.endpoints, self.detail = tuple(endpoints), detail
        super().__init__(
            f"cannot reach a Zenoh router at {', '.join(self.endpoints) or '(no endpoint)'} "
            f"({detail})"
        )


class MessageError(EpiservoError, ValueError):
    """A wire message could not be decoded or failed validation.

    Attributes: ``schema`` (the expected or announced schema name, if known) and ``reason``.
    """

    def __init__(self, reason: str, schema: str | None = None):
        self.schema, self.reason = schema, reason
        super().__init__(f"{schema}: {reason}" if schema else reason)


class Ros2Unavailable(EpiservoError):
    """The ``dds`` transport of the ROS 2 drivers needs rclpy and the ROS 2 message
    packages, which are not installed (``detail``: what the import said)."""

    exit_status = 2

    def __init__(self, detail: str):
        self.detail = detail
        super().__init__(
            f"the ROS 2 'dds' transport needs rclpy ({detail}): pip install 'episervo[ros2]' "
            "(or choose --transport zenoh-bridge, which needs no ROS)"
        )
