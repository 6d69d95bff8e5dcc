"""A deployment made on the fly for one launch: what makes ``episervo launch FILE`` secure by
default (docs/security.md, "Secure by default").

A launch file that starts its own router and names no Zenoh configs (deploy/sim.toml, the
shipped ones) gets, in ``{run}/secure/``, a CA and certificates for that run alone, the
router's TLS and access control, one client config per process (by its role) and
``clients/operator.json5`` and ``clients/viewer.json5`` for the user's tools, which find them
through the run's record (``episervo status`` etc. need no flag). Nothing else on the host can
move the robot or release its e-stop: a client with no certificate of this CA cannot connect.
``episervo launch FILE --insecure`` keeps the plain loopback setup (tests and studies that
want it say so)."""

from __future__ import annotations

from pathlib import Path

from .layout import Deployment, _json5, client_config, init_deployment
from .roles import ROLES

#: roles that have a certificate in a deployment; any other process role joins as a viewer
_CERT_ROLES = {r.name for r in ROLES}


def cert_role(process_role: str) -> str:
    """The certificate a process of launch role ``process_role`` uses (setup steps and
    ``other`` processes watch only)."""
    return process_role if process_role in _CERT_ROLES else "viewer"


def secure_run(root: Path, robot: str, port: int, processes: list[tuple[str, str]]) -> Deployment:
    """Write the run's deployment into ``root`` for a router on ``tls/127.0.0.1:port``.

    processes: (name, launch role) of every process of the launch; each one not named for a
    role gets ``zenoh/<name>.json5`` with the certificate of :func:`cert_role`."""
    d = init_deployment(root, robot, sim=True, port=port, force=True)
    d.launch_file.unlink()  # the launch file run is the user's; this folder only secures it
    for name, role in processes:
        cfg = d.node_config(name)
        if role != "router" and not cfg.exists():
            who = cert_role(role)
            _json5(
                cfg,
                f"The process {name!r} of this run (the {who} role).",
                client_config(d.root, who, d.endpoints[:1]),
            )
    d.files = sorted(p for p in Path(root).rglob("*") if p.is_file())
    return d
