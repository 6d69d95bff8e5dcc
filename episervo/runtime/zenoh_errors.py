"""Zenoh's errors as one line with the likely cause and the fix.

Zenoh raises ``zenoh.ZError`` with the text of a Rust error, often over several lines and
ending in the Rust source file it came from. :func:`explain` turns one into an
:class:`~episervo.errors.EpiservoError`: a router that cannot be reached
(:class:`~episervo.errors.RouterUnreachable`: what to start, or which ``--connect`` /
``--config`` to give; a TLS endpoint without a client configuration gets the deployment's
``clients/operator.json5``; a configuration naming a certificate that is not there gets that
file), a bad endpoint, an address already in use, a bad configuration file (its name, the bad
key or value, the line, a close key). :func:`read_config` reads a configuration file with
those errors. Used wherever a session is opened (:meth:`episervo.runtime.Node.__enter__`,
the options' config file)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import zenoh

from ..errors import ConfigError, EpiservoError, RouterUnreachable
from ..program.exits import EXPLAINERS
from ..suggest import did_you_mean

#: a Rust error's "at /path/file.rs:123." tail
_RUST_AT = re.compile(r"\s*\bat /\S+?\.rs:\d+\.?")
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|unixsock-stream|ws)/.+")
#: the TLS settings of a client configuration that name files
_TLS_FILES = ("root_ca_certificate", "connect_private_key", "connect_certificate")

START_HINT = (
    "no launch running? start one with 'episervo launch FILE --detach', or give --connect/--config"
)


class ZenohFailure(EpiservoError):
    """A Zenoh error none of the known causes explains (its text, without Rust locations)."""

    exit_status = 1


def clean(text: str) -> str:
    """Zenoh's error text on one line, without the Rust source locations."""
    return " ".join(_RUST_AT.sub("", str(text)).split()).strip(" .")


def _location(text: str) -> str:
    m = re.search(r"line: (\d+), column: (\d+)", text) or re.search(r"-->\s*(\d+):(\d+)", text)
    return f" at line {m.group(1)}, column {m.group(2)}" if m else ""


def _config_problem(text: str) -> str:
    """What is wrong in a configuration (file or inserted value), from Zenoh's text."""
    where = _location(text)
    m = re.search(r"unknown field `([^`]+)`, expected one of ([^\"]*)", text)
    if m:
        known = re.findall(r"`([^`]+)`", m.group(2))
        return f"unknown key {m.group(1)!r}{where}{did_you_mean(m.group(1), known)}"
    m = re.search(r"unknown variant `([^`]+)`, expected one of ([^\"]*)", text)
    if m:
        known = re.findall(r"`([^`]+)`", m.group(2))
        return (
            f"bad value {m.group(1)!r}{where}: expected one of {', '.join(known)}"
            f"{did_you_mean(m.group(1), known)}"
        )
    m = re.search(r'msg: "(.*?)", location', text)
    if m:
        return f"{clean(m.group(1))}{where}".replace('\\"', '"')
    m = re.search(r"=\s*(expected [^\n]*)", text)
    if m:  # a JSON5 syntax error: "--> 1:1 | ... = expected array, ..."
        return f"not valid JSON5{where}: {clean(m.group(1))}"
    m = re.search(r"^(.*?) \(os error \d+\)", text)
    if m:
        return f"cannot read it: {m.group(1)}"
    return clean(text)


def read_config(path: str) -> zenoh.Config:
    """``zenoh.Config.from_file(path)``; ConfigError naming the file and what is wrong."""
    if not Path(path).is_file():
        why = "it is a folder" if Path(path).is_dir() else "no such file"
        raise ConfigError(f"cannot read the Zenoh configuration: {why}", path)
    try:
        return zenoh.Config.from_file(path)
    except zenoh.ZError as exc:
        text = str(exc)
        problem = (
            "not UTF-8 text (a binary file?)" if "valid UTF-8" in text else _config_problem(text)
        )
        raise ConfigError(f"bad Zenoh configuration: {problem}", path) from None


def config_endpoints(config: str | None) -> tuple[str, ...]:
    """The ``connect/endpoints`` a configuration file names (none if it cannot be read)."""
    if not config:
        return ()
    try:
        eps = json.loads(zenoh.Config.from_file(config).get_json("connect/endpoints"))
    except (zenoh.ZError, ValueError, OSError):
        return ()
    if isinstance(eps, dict):  # per mode
        eps = [e for v in eps.values() for e in (v or [])]
    return tuple(str(e) for e in eps or ())


def _missing_tls_files(config: str) -> list[str]:
    try:
        tls = json.loads(zenoh.Config.from_file(config).get_json("transport/link/tls"))
    except (zenoh.ZError, ValueError, OSError):
        return []
    return [
        f"{tls[k]} ({k})"
        for k in _TLS_FILES
        if isinstance(tls, dict) and isinstance(tls.get(k), str) and not Path(tls[k]).is_file()
    ]


def unreachable(endpoints: tuple[str, ...], config: str | None) -> RouterUnreachable:
    """The error for a session that reached no router at ``endpoints``, with the likely cause:
    a bad endpoint, TLS without a client configuration, a missing certificate, or no launch."""
    eps = endpoints or config_endpoints(config)
    bad = [e for e in eps if not _ENDPOINT.match(e)]
    if bad:
        return RouterUnreachable(
            eps, f"bad endpoint {bad[0]!r}: expected PROTOCOL/HOST:PORT, e.g. tcp/127.0.0.1:7447"
        )
    secure = any(e.startswith(("tls/", "quic/")) for e in eps)
    if secure and not config:
        hint = (
            "a TLS endpoint needs a client configuration with certificates: give --config "
            "DIR/clients/operator.json5 (or viewer.json5) of the deployment, docs/security.md"
        )
    elif config and _missing_tls_files(config):
        hint = f"{config} names certificate files that are not there: " + ", ".join(
            _missing_tls_files(config)
        )
    elif secure:
        hint = (
            f"is its router running? are the certificates of {config} from the same deployment? "
            "(docs/security.md)"
        )
    else:
        hint = START_HINT
    return RouterUnreachable(eps, hint)


def explain(
    exc: BaseException, connect: tuple[str, ...] = (), config: str | None = None
) -> EpiservoError:
    """One line for a Zenoh error raised while a session was configured or opened with the
    endpoints ``connect`` and the configuration file ``config`` (see the module docstring)."""
    text = str(exc)
    m = re.search(r"Endpoints must be of the form [^:]*: (.*?) at /", text)
    if m:
        return ConfigError(
            f"bad endpoint {m.group(1).strip()!r}: expected PROTOCOL/HOST:PORT, "
            "e.g. tcp/127.0.0.1:7447"
        )
    if "Unable to connect to any of" in text:
        if not connect:
            connect = tuple(re.findall(r"Single\(([^)]*)\)", text))
        return unreachable(connect, config)
    m = re.search(r"(?:Can not|Cannot) create a new \w+ listener bound to (\S+?):", text)
    if m:
        why = "address already in use" if "Address already in use" in text else clean(text)
        return ConfigError(
            f"cannot listen on {m.group(1)}: {why} (another router or launch there? "
            "give another port)"
        )
    if "JSON error" in text or "Json5Err" in text or "-->" in text:
        return ConfigError(f"bad Zenoh configuration: {_config_problem(text)}", config or None)
    return ZenohFailure(f"Zenoh: {clean(text)}")


def explain_zenoh_error(exc: BaseException) -> EpiservoError | None:
    """The one line of a Zenoh error for the entry points' handler (episervo.program.exits),
    None for any other exception."""
    return explain(exc) if isinstance(exc, zenoh.ZError) else None


EXPLAINERS.append(explain_zenoh_error)
