"""The security of a launch: the deployment made for its run when the file starts its own
router and names no Zenoh configs (secure by default, :mod:`episervo.deploy.run_deployment`),
or the clients folder of the deployment a file comes from (``episervo deploy init``). The
clients folder goes into the run's record, where the tools find their configs."""

from __future__ import annotations

from pathlib import Path

from .isolation import free_port, tcp_host_port
from .spec import LaunchSpec, Role, zenoh_config_of


def wants_deployment(spec: LaunchSpec, insecure: bool) -> bool:
    """Whether the launch gets a deployment of its own: not ``--insecure``, no Zenoh configs
    named by the file, and a router of its own."""
    return not insecure and spec.zenoh_configs is None and bool(spec.with_role(Role.ROUTER))


def secure_spec(spec: LaunchSpec, run: Path) -> str:
    """Secure ``spec`` by a deployment made for this run (``{run}/secure``): its router
    listens on TLS, every process gets the client config of its role. Returns the clients
    folder."""
    from ..deploy.run_deployment import secure_run

    host, port = ("127.0.0.1", free_port()) if not spec.connect else tcp_host_port(spec.connect)
    procs = [(p.name, p.role.value) for p in spec.processes if p.connect_args]
    procs.append(("recorder", "recorder"))
    d = secure_run(run / "secure", spec.robot, port, procs)
    spec.zenoh_configs = str(d.root / "zenoh")
    spec.connect = f"tls/{host}:{port}"
    return str(d.root / "clients")


def deployment_clients(spec: LaunchSpec) -> str | None:
    """A deployment's launch file (`deploy init`): its people's configs sit beside zenoh/
    (None when there is no such folder, or the launch is plain)."""
    if spec.zenoh_configs is None:
        return None
    near = Path(zenoh_config_of(spec, "launch") or ".").parent.parent / "clients"
    return str(near) if near.is_dir() else None
