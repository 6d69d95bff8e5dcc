"""Launches do not collide: free ports, refused taken ones, one launch per robot name."""

from __future__ import annotations

import random
import socket
import time
from pathlib import Path

from ..errors import ConfigError


def ephemeral_range() -> tuple[int, int]:
    """The kernel's range for the local ports of outgoing connections (Linux; else IANA's)."""
    try:
        lo, hi = (
            int(v) for v in Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
        )
        return lo, hi
    except (OSError, ValueError):
        return 49152, 65535


def free_port(host: str = "127.0.0.1", rng: random.Random | None = None) -> int:
    """A port free on ``host`` now, for a router to listen on: drawn at random below the
    kernel's ephemeral range. A port the OS gives out for ``bind(0)`` lies inside that range,
    where any outgoing connection (a node joining another launch's router) may take it as
    its local port before this router binds it; below the range only listeners compete."""
    rng = rng or random.SystemRandom()
    lo, hi = ephemeral_range()
    for _ in range(200):
        port = rng.randint(10000, 65535)
        if not lo <= port <= hi and not port_in_use(host, port):
            return port
    with socket.socket() as s:  # a crowded host: fall back to what the OS gives out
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
