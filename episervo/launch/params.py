"""Parameters in a launch: a process's ``[process.params]`` table and ``episervo launch
--set NAME.KEY=VALUE``, checked against the configuration of the process's role
(docs/parameters.md) before anything starts, and handed to the node as ``--param
KEY=VALUE`` flags."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ..errors import ConfigError
from ..params import checked_changes, flatten
from ..node_params import NODE_PARAMS, config_class
from ..runtime.params import split_setting
from ..suggest import did_you_mean

if TYPE_CHECKING:
    from .spec import LaunchSpec, ProcessSpec


def _config_of(ps: "ProcessSpec", where: str, source: str) -> type:
    cls = config_class(ps.role.value)
    if cls is None:
        raise ConfigError(
            f"{where}: a {ps.role.value} has no parameters; the roles with parameters: "
            f"{', '.join(NODE_PARAMS)} (docs/parameters.md)",
            source,
        )
    return cls


def process_params(ps: "ProcessSpec", table: Any, where: str, source: str) -> dict[str, Any]:
    """A ``[process.params]`` table, flat (``limits.v_max``) and checked: key, type, range."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where} params: expected a table of KEY = VALUE, got {table!r}", source)
    if not table:
        return {}
    cls = _config_of(ps, where, source)
    return checked_changes(cls, flatten(table), f"{source}: {where} params")


def apply_sets(spec: "LaunchSpec", sets: list[str] | tuple[str, ...]) -> None:
    """``--set NAME.KEY=VALUE`` (NAME: a process of the file): over its ``[process.params]``."""
    names = [p.name for p in spec.processes]
    for text in sets:
        setting, value = split_setting(text, "--set")
        name, dot, key = setting.partition(".")
        if not dot or not key:
            raise ConfigError(
                f"--set: expected NAME.KEY=VALUE (e.g. controller.alpha=2), got {text!r}"
            )
        ps = next((p for p in spec.processes if p.name == name), None)
        if ps is None:
            hint = did_you_mean(name, names) or f"; its processes: {', '.join(names)}"
            raise ConfigError(f"--set {text}: no process {name!r} in {spec.source}{hint}")
        cls = _config_of(ps, f"--set {text}: process {name!r}", spec.source)
        ps.params.update(checked_changes(cls, {key: value}, f"--set {name}"))
