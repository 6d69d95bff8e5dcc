"""Launch files (TOML): what to run, in which role, with which restart policy.

Every key is documented in docs/launch.md (a test keeps the two in step with
:data:`LAUNCH_KEYS` and :data:`PROCESS_KEYS`)."""

from __future__ import annotations

import enum
import importlib.util
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..errors import ConfigError
from ..runtime.keys import check_robot_name
from .params import process_params
from ..suggest import close_matches, did_you_mean


class Role(str, enum.Enum):
    """What a process is to the launcher. router: started first, the launch waits until it
    listens, stopped last. setup: runs to completion before the next process starts (e.g.
    rendering a desired image); a failure aborts the launch. recorder: started right after
    the router; the launch waits for its token, and stops it after every publisher. judge:
    writes ``{run}/metrics.json`` (simulation ground truth); at the terminal phase the
    launch waits for it to finish. The device and algorithm roles are for status and the
    summary; ``other`` for anything else."""

    ROUTER = "router"
    SETUP = "setup"
    RECORDER = "recorder"
    BASE = "base"
    CAMERA = "camera"
    TRACKER = "tracker"
    CONTROLLER = "controller"
    JUDGE = "judge"
    VIEWER = "viewer"
    OTHER = "other"


class Restart(str, enum.Enum):
    """never: an exit is reported, not restarted. on-failure: restarted after a nonzero exit.
    always: restarted after any exit."""

    NEVER = "never"
    ON_FAILURE = "on-failure"
    ALWAYS = "always"


#: [launch] keys and their meaning (docs/launch.md says the same at length)
LAUNCH_KEYS = {
    "robot": "key namespace of every node (episervo/<robot>/...)",
    "connect": "router endpoint every node connects to; default: a free loopback port",
    "max_wall_s": "give up after this many seconds of wall time (exit status 3)",
    "max_start_failures": "a child exiting this many times at start aborts the launch",
    "start_window_s": "an exit within this many seconds of a start is a start failure",
    "zenoh_configs": "a folder of Zenoh configs: <name>.json5 is given to the process of that "
    "name as --config, launch.json5 is the launcher's own session (a deployment's DIR/zenoh)",
    "ros_domain": 'the children\'s ROS_DOMAIN_ID: "free" (a domain no DDS participant of this '
    "host is in, and discovery on this host only) or a number 0-232; an ROS_DOMAIN_ID in the "
    "environment wins",
}
#: [[process]] keys
PROCESS_KEYS = {
    "name": "the process's name: its log is {run}/<name>.log",
    "role": "one of the Role values",
    "module": "run as `python -m <module>` (exactly one of module and script)",
    "script": "run a Python file; a relative path is from the launch file's folder",
    "args": "arguments; {run}, {robot}, {connect} and {bridge} are substituted",
    "restart": "never | on-failure | always",
    "max_restarts": "restarts allowed over the launch (then the child stays down)",
    "restart_delay_s": "wait this long before a restart",
    "connect_args": "append --connect <endpoint> --robot <robot> (default true; false for "
    "the router and for programs that do not take them)",
    "params": "a table of the node's parameters (docs/parameters.md), given to it as --param "
    "KEY=VALUE; checked against its role's before anything starts",
}


@dataclass(kw_only=True)
class ProcessSpec:
    name: str
    role: Role
    module: str | None = None
    script: str | None = None
    args: list[str] = field(default_factory=list)
    restart: Restart = Restart.ON_FAILURE
    max_restarts: int = 5
    restart_delay_s: float = 1.0
    connect_args: bool = True
    #: the node's parameters, flat (``limits.v_max``) and checked (docs/parameters.md)
    params: dict = field(default_factory=dict)

    def option(self, flag: str, default: str | None = None) -> str | None:
        """The value after ``flag`` in ``args`` (``--flag V`` or ``--flag=V``; the last one
        given, as argparse takes it; the flag spelt in full), else ``default``."""
        found = default
        for i, a in enumerate(self.args):
            if a == flag and i + 1 < len(self.args):
                found = self.args[i + 1]
            elif a.startswith(flag + "="):
                found = a[len(flag) + 1 :]
        return found


@dataclass(kw_only=True)
class LaunchSpec:
    robot: str = "sim"
    connect: str | None = None
    max_wall_s: float = 600.0
    max_start_failures: int = 3
    start_window_s: float = 10.0
    zenoh_configs: str | None = None
    ros_domain: str | int | None = None
    processes: list[ProcessSpec] = field(default_factory=list)
    source: str = ""

    def with_role(self, role: Role) -> list[ProcessSpec]:
        return [p for p in self.processes if p.role == role]

    def pipeline_depth(self) -> int:
        """A lockstep launch's pipeline depth: its base's ``--delay-frames`` (0 without)."""
        return max(
            (int(p.option("--delay-frames", "0")) for p in self.with_role(Role.BASE)), default=0
        )


def _enum(cls, value, what: str, source: str):
    try:
        return cls(value)
    except (ValueError, TypeError):
        known = [v.value for v in cls]
        raise ConfigError(
            f"{what} must be one of {known}, got {value!r}"
            + (did_you_mean(value, known) if isinstance(value, str) else ""),
            source,
        ) from None


#: the longest duration a launch file may give, seconds (about 31 years): larger values
#: are typing errors, and overflow the waits they end up in
MAX_SECONDS = 1e9
#: a process name is a file name in the run folder ({run}/<name>.log): no path, no '.' or
#: '..', no hidden file
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
#: names a process cannot take: the launcher's own files ({run}/launch.log, launch.json,
#: <zenoh_configs>/launch.json5)
RESERVED_NAMES = ("launch",)
_MODULE = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")
#: what args may substitute ({bridge}: a second free loopback endpoint of the launch, for a
#: Zenoh bridge such as zenoh-bridge-ros2dds or the simulated ROS 2 robot's stand-in)
PLACEHOLDERS = ("run", "robot", "connect", "bridge")


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _whole(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _args_ok(v: Any) -> bool:
    if not isinstance(v, list) or not all(isinstance(a, str) for a in v):
        return False
    try:
        for a in v:
            a.format(**{k: "" for k in PLACEHOLDERS})
    except (KeyError, IndexError, ValueError):
        return False
    return True


_SECONDS = "a number of seconds in (0, 1e9]"
#: key -> (check, what is expected): the value checks of [launch] and [[process]]
LAUNCH_CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "robot": (lambda v: isinstance(v, str), "a string"),
    "connect": (
        lambda v: isinstance(v, str) and bool(re.fullmatch(r"(tcp|tls)/\S+:\d+", v)),
        'an endpoint string like "tcp/127.0.0.1:7447"',
    ),
    "max_wall_s": (lambda v: _number(v) and 0 < v <= MAX_SECONDS, _SECONDS),
    "max_start_failures": (lambda v: _whole(v) and v >= 1, "a whole number >= 1"),
    "start_window_s": (
        lambda v: _number(v) and 0 <= v <= MAX_SECONDS,
        "a number of seconds in [0, 1e9]",
    ),
    "zenoh_configs": (lambda v: isinstance(v, str) and bool(v), "a folder (a string)"),
    "ros_domain": (
        lambda v: v == "free" or (_whole(v) and 0 <= v <= 232),
        '"free" or a ROS domain id 0-232',
    ),
}
PROCESS_CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "name": (
        lambda v: isinstance(v, str) and bool(_NAME.fullmatch(v)) and v not in RESERVED_NAMES,
        "a name safe as a file name: 1-64 letters, digits, '_', '.' or '-', starting with a "
        f"letter, digit or '_' (not {', '.join(map(repr, RESERVED_NAMES))})",
    ),
    "role": (lambda v: isinstance(v, str), "a string (a role)"),
    "module": (
        lambda v: isinstance(v, str) and bool(_MODULE.fullmatch(v)),
        'a dotted module name, e.g. "episervo_services.base"',
    ),
    "script": (lambda v: isinstance(v, str) and bool(v), "a file path (a string)"),
    "args": (
        _args_ok,
        "a list of strings, with only {run}, {robot}, {connect} and {bridge} in braces ({{ }} "
        "for a brace)",
    ),
    "restart": (lambda v: isinstance(v, str), "a string (a restart policy)"),
    "max_restarts": (lambda v: _whole(v) and v >= 0, "a whole number >= 0"),
    "restart_delay_s": (
        lambda v: _number(v) and 0 <= v <= MAX_SECONDS,
        "a number of seconds in [0, 1e9]",
    ),
    "connect_args": (lambda v: isinstance(v, bool), "true or false"),
}


def _shown(v: Any) -> str:
    """An offending value for an error: its TOML-ish repr (cut) and, for text, that it is."""
    r = repr(v)
    r = r if len(r) <= 60 else r[:57] + "..."
    return f"{r} (a string)" if isinstance(v, str) else r


def _check_values(
    table: dict, checks: dict[str, tuple[Callable[[Any], bool], str]], where: str, source: str
) -> None:
    for key, value in table.items():
        if key in checks and not checks[key][0](value):
            raise ConfigError(
                f"{where} {key}: expected {checks[key][1]}, got {_shown(value)}", source
            )


def _unknown(bad: list[str], known, lead: str, source: str) -> ConfigError:
    """The error for unknown keys, a close known key suggested for each."""
    parts = []
    for b in bad:
        m = close_matches(b, known)
        parts.append(f"{b!r} (did you mean {' or '.join(map(repr, m))}?)" if m else repr(b))
    return ConfigError(
        f"{lead} {', '.join(parts)}; known: {', '.join(sorted(known))} (docs/launch.md)",
        source,
    )


#: the packages' names before they installed under the project's own (a launch file that
#: still spells one of ours the old way is refused with the new name; a user's own package
#: of the old name is theirs and runs)
RENAMED = {"services": "episervo_services", "sim": "episervo_sim"}


def _module_exists(name: str) -> bool:
    """Whether ``python -m name`` finds a module (a user's own ``sim`` package included;
    this checkout's ``sim/`` folder, imported by that name, refuses and is not one)."""
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def load_launch(path: str | Path) -> LaunchSpec:
    """Read and check a launch file: unknown keys, missing roles, modules that cannot be
    imported and scripts that do not exist are errors naming the process."""
    p = Path(path)
    d = _read_toml(p)
    bad = sorted(set(d) - {"launch", "process"})
    if bad:
        raise _unknown(bad, ["launch", "process"], "unknown table(s)", str(p))
    spec = _launch_table(d.get("launch", {}), str(p))
    names = set()
    for i, pr in enumerate(_process_tables(d.get("process", []), str(p))):
        where = f"[[process]] #{i + 1} ({pr.get('name', '?')})"
        ps = _process(pr, where, str(p))
        if ps.name in names:
            raise ConfigError(f"{where}: the name {ps.name!r} is used twice", str(p))
        names.add(ps.name)
        _check_program(spec, ps, where)
        if ps.role == Role.ROUTER:
            ps.connect_args = pr.get("connect_args", False)
        spec.processes.append(ps)
    if len(spec.with_role(Role.ROUTER)) > 1:
        raise ConfigError('at most one process may have role = "router"', str(p))
    if spec.zenoh_configs is not None and zenoh_config_of(spec, "launch") is None:
        raise ConfigError(
            f"zenoh_configs = {spec.zenoh_configs!r}: no launch.json5 there (the launcher's "
            "own session; `episervo deploy init` writes one)",
            str(p),
        )
    return spec


def _read_toml(p: Path) -> dict:
    """The launch file's TOML (an unreadable, binary or invalid file is a ConfigError)."""
    try:
        text = p.read_bytes().decode("utf-8")
        return tomllib.loads(text)
    except OSError as exc:
        raise ConfigError(f"cannot read launch file: {exc.strerror}", str(p)) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"not a launch file: byte {exc.start} is not UTF-8 text (a binary file?); a launch "
            "file is TOML text (docs/launch.md)",
            str(p),
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", str(p)) from None


def _launch_table(top: Any, source: str) -> LaunchSpec:
    """The checked ``[launch]`` table, as a spec with no processes yet."""
    if not isinstance(top, dict):
        raise ConfigError(f"launch: expected a [launch] table, got {_shown(top)}", source)
    bad = sorted(set(top) - set(LAUNCH_KEYS))
    if bad:
        raise _unknown(bad, LAUNCH_KEYS, "unknown [launch] key(s)", source)
    _check_values(top, LAUNCH_CHECKS, "[launch]", source)
    spec = LaunchSpec(**top, source=source)
    try:
        check_robot_name(spec.robot)
    except ConfigError as exc:
        raise ConfigError(f"[launch] {exc}", source) from None
    return spec


def _process_tables(procs: Any, source: str) -> list[dict]:
    """The ``[[process]]`` tables: a non-empty list of tables."""
    if not isinstance(procs, list) or not all(isinstance(pr, dict) for pr in procs):
        raise ConfigError(
            "process: expected [[process]] tables (double brackets, one per process), got "
            + _shown(procs),
            source,
        )
    if not procs:
        raise ConfigError("no [[process]] entries", source)
    return procs


def _process(pr: dict, where: str, source: str) -> ProcessSpec:
    """One checked ``[[process]]`` table (``where`` names it in errors): its keys, values,
    role, restart policy and parameters."""
    bad = sorted(set(pr) - set(PROCESS_KEYS))
    if bad:
        raise _unknown(bad, PROCESS_KEYS, f"{where}: unknown key(s)", source)
    for key in ("name", "role"):
        if key not in pr:
            raise ConfigError(f"{where}: missing {key!r}", source)
    _check_values(pr, PROCESS_CHECKS, where, source)
    ps = ProcessSpec(
        **{
            **pr,
            "role": _enum(Role, pr["role"], f"{where} role", source),
            "restart": _enum(Restart, pr.get("restart", "on-failure"), f"{where} restart", source),
        }
    )
    ps.params = process_params(ps, pr.get("params", {}), where, source)
    return ps


def _check_program(spec: LaunchSpec, ps: ProcessSpec, where: str) -> None:
    """Exactly one of module (importable, not spelt by its old package name) or script (an
    existing file)."""
    source = spec.source
    if (ps.module is None) == (ps.script is None):
        raise ConfigError(f"{where}: give exactly one of module or script", source)
    if ps.module is not None:
        if not _module_exists(ps.module):
            old = ps.module.split(".")[0]
            new = f"{RENAMED.get(old, old)}{ps.module[len(old) :]}"
            if old in RENAMED and _module_exists(new):  # an old spelling of one of ours
                raise ConfigError(
                    f"{where}: module {ps.module!r} is {new!r} now (write module = {new!r}; "
                    "sim/ and services/ install under episervo's name)",
                    source,
                )
            raise ConfigError(f"{where}: No module named {ps.module!r}", source)
    else:
        script = script_path(spec, ps)
        if not script.is_file():
            raise ConfigError(f"{where}: no script {script}", source)


def zenoh_config_of(spec: LaunchSpec, name: str) -> str | None:
    """The Zenoh config file of process (or launcher session) ``name``: ``zenoh_configs``/
    <name>.json5 when that file exists, else None."""
    if spec.zenoh_configs is None:
        return None
    d = Path(spec.zenoh_configs)
    d = d if d.is_absolute() else Path(spec.source).resolve().parent / d
    f = d / f"{name}.json5"
    return str(f) if f.is_file() else None


def script_path(spec: LaunchSpec, ps: ProcessSpec) -> Path:
    s = Path(ps.script)
    return s if s.is_absolute() else Path(spec.source).resolve().parent / s
