"""Launches do not collide: free ports, refused taken ones, one launch per robot name."""

from __future__ import annotations

import socket
import time

from ..errors import ConfigError


def free_port(host: str = "127.0.0.1") -> int:
    """A port the OS has just given out on ``host`` (bound, then released for the router)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def tcp_host_port(endpoint: str) -> tuple[str, int]:
    """("127.0.0.1", 7447) from "tcp/127.0.0.1:7447"; ConfigError for other endpoints."""
    proto, _, rest = endpoint.partition("/")
    host, _, port = rest.rpartition(":")
    if proto not in ("tcp", "tls") or not host or not port.isdigit():
        raise ConfigError(f"expected an endpoint like tcp/127.0.0.1:7447, got {endpoint!r}")
    return host.strip("[]"), int(port)


def port_in_use(host: str, port: int) -> bool:
    """True when something already listens on (host, port)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return True
    return False


def wait_listening(host: str, port: int, timeout: float, alive=lambda: True) -> bool:
    """Wait (bounded) until a TCP connection to (host, port) succeeds, while ``alive()``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and alive():
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False
