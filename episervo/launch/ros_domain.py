"""A ROS 2 domain of the launch's own, so two launches with ROS 2 processes on one host never
hear each other, as two launches never share a router.

``[launch] ros_domain = "free"`` gives every child ``ROS_DOMAIN_ID`` = a domain in which no
DDS participant of this host takes part now, and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
(a launch whose ROS 2 side is all on this host: the simulated robot). A whole number gives
that domain (a real robot's, whose drivers run in it), and the discovery range is left as
the environment has it. Either way a ``ROS_DOMAIN_ID`` already in the launcher's
environment wins: the user chose it.

A domain is taken when a participant's unicast discovery port is bound on this host: the
RTPS well-known ports, 7400 + 250 d + 10 + 2 p for participant p of domain d (Fast DDS,
Cyclone DDS and Connext alike), checked for the first :data:`PARTICIPANTS` participants.
"""

from __future__ import annotations

import random
import socket
from collections.abc import Mapping

#: the domains a free one is drawn from: every port of these stays below the kernel's
#: ephemeral range (domain 101's last user port is 32766)
FREE_DOMAINS = range(1, 102)
#: participants of a domain whose ports are checked
PARTICIPANTS = 10


def discovery_port(domain: int, participant: int) -> int:
    """The RTPS unicast discovery (metatraffic) port of a participant, UDP."""
    return 7400 + 250 * domain + 10 + 2 * participant


def domain_in_use(domain: int) -> bool:
    """True when a DDS participant of this host is in ``domain`` (one of its first
    :data:`PARTICIPANTS` discovery ports is bound)."""
    for p in range(PARTICIPANTS):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("0.0.0.0", discovery_port(domain, p)))
            except OSError:
                return True
    return False


def free_domain(rng: random.Random | None = None) -> int:
    """A domain of :data:`FREE_DOMAINS` with no participant on this host, drawn at random (two
    launches starting together rarely draw the same); the last one tried if all are taken."""
    rng = rng or random.SystemRandom()
    domains = list(FREE_DOMAINS)
    rng.shuffle(domains)
    for d in domains:
        if not domain_in_use(d):
            return d
    return domains[-1]


def ros_env(ros_domain: str | int | None, environ: Mapping[str, str]) -> dict[str, str]:
    """The ROS 2 variables a launch gives its children (added to ``environ``): none without
    ``ros_domain``; the environment's own ``ROS_DOMAIN_ID`` kept."""
    if ros_domain is None or "ROS_DOMAIN_ID" in environ:
        return {}
    if ros_domain == "free":
        out = {"ROS_DOMAIN_ID": str(free_domain())}
        if "ROS_AUTOMATIC_DISCOVERY_RANGE" not in environ:
            out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        return out
    return {"ROS_DOMAIN_ID": str(ros_domain)}
