"""The runs of this checkout: one small record per launch, so that ``episervo ps`` lists them
and every live tool finds the running robot by itself (:mod:`.discovery`).

Records live in the per-user state folder, one folder per checkout of episervo
(``$XDG_STATE_HOME/episervo/<checkout>/runs/``, default ``~/.local/state/...``): a bare
``episervo stop`` or ``status`` in one project never reaches another project's launch. A
record is written when a launch starts and rewritten when it ends (its verdict and exit
status), so ended runs stay listed; a record whose launcher died without ending it reads as
``died``. The newest :data:`KEEP` records are kept.

A record, as JSON::

    id        the run folder's name           run       the run folder (absolute)
    file      the launch file (absolute)      robot     the robot's name
    connect   the router's endpoint           clients   the secure run's clients/ folder, or null
    pid       the launcher's pid              started   epoch seconds
    pid_id    the boot and start time of that pid (a reused pid is not taken for it)
    detached  launched with --detach          keep_alive  serving after its verdict
    kind      launch, or router (a router alone: `episervo router`)
    state     running | ended | died          ended     epoch seconds, or null
    verdict   the controller's terminal phase, or null   rc  the launcher's exit status"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

#: how many run records a checkout keeps (the oldest are forgotten, not their run folders)
KEEP = 50


def checkout_root() -> Path:
    """The folder this episervo is installed from (the checkout, for an editable install)."""
    return Path(__file__).resolve().parents[2]


def state_root() -> Path:
    """This checkout's folder in the per-user state folder (created on first use)."""
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    root = checkout_root()
    tag = hashlib.sha1(str(root).encode()).hexdigest()[:10]
    d = Path(base) / "episervo" / f"{root.name}-{tag}"
    d.mkdir(parents=True, exist_ok=True)
    return d


def runs_dir() -> Path:
    d = state_root() / "runs"
    d.mkdir(parents=True, exist_ok=True)
    return d


def alive(pid: int) -> bool:
    """The process exists and has not exited (a zombie its parent has not reaped yet counts
    as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # no /proc here: the signal test is all there is
    return stat.rpartition(")")[2].split()[0] != "Z"


def process_identity(pid: int) -> str | None:
    """What tells this process from a later one that reuses its pid: the boot and the
    process's start time (``/proc/PID/stat`` field 22); None where /proc cannot say."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        stat = Path(f"/proc/{pid}/stat").read_text()
        return f"{boot}:{stat.rpartition(')')[2].split()[19]}"
    except (OSError, IndexError):
        return None


def same_process(pid: int | None, identity: str | None) -> bool:
    """``pid`` is alive and, when ``identity`` was recorded, still the process it was (not a
    later one that reuses the number, after a crash or a reboot)."""
    if not pid or not alive(int(pid)):
        return False
    return identity is None or process_identity(int(pid)) in (identity, None)


#: the fields every record has (a record without them is damage and is forgotten)
REQUIRED = ("id", "run", "robot", "connect", "pid", "started", "state")


def _path(run: str | Path) -> Path:
    key = hashlib.sha1(str(Path(run).resolve()).encode()).hexdigest()[:16]
    return runs_dir() / f"{key}.json"


def write_record(rec: dict) -> None:
    """Write (or rewrite) the record of ``rec["run"]`` atomically. The state folder is the
    user's, not the run's: a full run folder does not stop it; a failure to write costs the
    listing, never the run (the caller gets the OSError and may say so)."""
    p = _path(rec["run"])
    tmp = p.with_name(p.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(rec) + "\n")
    os.replace(tmp, p)


def update_record(run: str | Path, only_pid: int | None = None, **changes) -> dict | None:
    """Merge ``changes`` into the record of ``run``; None if it has none (or, with
    ``only_pid``, if it is the record of another launcher)."""
    p = _path(run)
    try:
        rec = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    if only_pid is not None and rec.get("pid") != only_pid:
        return None
    rec.update(changes)
    write_record(rec)
    return rec


def _state(rec: dict) -> str:
    if rec.get("state") == "running" and not same_process(rec.get("pid"), rec.get("pid_id")):
        return "died"
    return str(rec.get("state") or "died")


def records() -> list[dict]:
    """Every run of this checkout, newest first, with ``state`` as it is now (a running
    record whose launcher is gone reads ``died``). Records of deleted run folders and all but
    the newest :data:`KEEP` are forgotten."""
    out = []
    for f in runs_dir().glob("*.json"):
        try:
            rec = json.loads(f.read_text())
            if not isinstance(rec, dict) or any(k not in rec for k in REQUIRED):
                raise ValueError("not a run record")
            rec["state"] = _state(rec)
            rec["started"] = float(rec.get("started") or 0.0)
        except (OSError, ValueError, TypeError):
            f.unlink(missing_ok=True)  # damaged: it can name no run
            continue
        if not Path(rec.get("run", "")).is_dir() and rec["state"] != "running":
            f.unlink(missing_ok=True)
            continue
        out.append(rec)
    out.sort(key=lambda r: r["started"], reverse=True)
    ended = [r for r in out if r["state"] != "running"]
    for old in ended[KEEP:]:  # a running launch is never forgotten, however old
        _path(old["run"]).unlink(missing_ok=True)
    forgotten = {r["run"] for r in ended[KEEP:]}
    return [r for r in out if r["run"] not in forgotten]


def live_records() -> list[dict]:
    return [r for r in records() if r["state"] == "running"]


def new_record(
    run: Path,
    file: str,
    robot: str,
    connect: str,
    clients: str | None = None,
    detached: bool = False,
    keep_alive: bool = False,
    kind: str = "launch",
) -> dict:
    """The record of a launch starting now in this process. kind: ``launch``, or ``router``
    for a launch of a router alone (``episervo router``)."""
    return {
        "kind": kind,
        "id": run.name,
        "run": str(run.resolve()),
        "file": str(Path(file).resolve()),
        "robot": robot,
        "connect": connect,
        "clients": clients,
        "pid": os.getpid(),
        "pid_id": process_identity(os.getpid()),
        "started": time.time(),
        "detached": detached,
        "keep_alive": keep_alive,
        "state": "running",
        "ended": None,
        "verdict": None,
        "rc": None,
    }
