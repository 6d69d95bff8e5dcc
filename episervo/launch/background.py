"""Launches in the background, in the manner of dora: ``episervo launch --detach``,
``episervo logs [NAME]`` and ``episervo stop``.

A detached launch is the same ``episervo launch`` in its own session, its console going to
``{run}/launch.log``. Each one leaves a record in the state folder
(``$XDG_STATE_HOME/episervo/launches``, default ``~/.local/state/episervo/launches``), so
``logs`` and ``stop`` find the newest live launch without being told."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from ..errors import ConfigError


def state_dir() -> Path:
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    d = Path(base) / "episervo" / "launches"
    d.mkdir(parents=True, exist_ok=True)
    return d


def alive(pid: int) -> bool:
    """The process exists and has not exited (an exited one its parent has not reaped yet,
    a zombie, counts as gone)."""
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


def detach(file: str, out: str | None, record: str | None, extra: Sequence[str] = ()) -> dict:
    """Start ``episervo launch file`` in the background (``extra``: more arguments of it);
    returns its record."""
    run = Path(out) if out else Path(tempfile.mkdtemp(prefix="episervo-run-"))
    run.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "episervo.cli", "launch", str(file), "--out", str(run)]
    if record:
        argv += ["--record", record]
    argv += list(extra)
    with open(run / "launch.log", "ab") as log:
        proc = subprocess.Popen(
            argv,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    rec = {
        "pid": proc.pid,
        "run": str(run.resolve()),
        "file": str(Path(file).resolve()),
        "started": time.time(),
    }
    (state_dir() / f"{proc.pid}.json").write_text(json.dumps(rec) + "\n")
    return rec


def launches(live_only: bool = True) -> list[dict]:
    """Records of the background launches, newest first (dead ones are forgotten)."""
    out = []
    for f in state_dir().glob("*.json"):
        try:
            rec = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if alive(int(rec["pid"])):
            out.append(rec)
        elif live_only:
            f.unlink(missing_ok=True)
    return sorted(out, key=lambda r: r["started"], reverse=True)


def find(run: str | None) -> dict:
    """The launch of run folder ``run``, or the newest live one."""
    if run is not None:
        p = Path(run).resolve()
        for rec in launches():
            if Path(rec["run"]) == p:
                return rec
        # a launch in the foreground (another terminal): its run folder names its pid
        try:
            own = json.loads((p / "launch.json").read_text())
            pid = int(own["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            pid = None
        live = pid if pid is not None and alive(pid) else None
        return {"pid": live, "run": str(p), "file": None, "started": None}
    recs = launches()
    if not recs:
        raise ConfigError(
            "no background launch is running (start one with "
            "`episervo launch FILE --detach`, or give --run DIR)"
        )
    return recs[0]


def log_path(rec: dict, name: str | None) -> Path:
    run = Path(rec["run"])
    p = run / (f"{name}.log" if name else "launch.log")
    if not p.exists():
        have = sorted(f.stem for f in run.glob("*.log"))
        raise ConfigError(f"no log {p.name} in {run}; logs there: {', '.join(have) or 'none'}")
    return p


def stop(rec: dict, timeout: float = 30.0) -> bool:
    """SIGTERM to the launcher (it stops its children), then wait; True once it is gone."""
    pid = rec.get("pid")
    if not pid or not alive(pid):
        return True
    os.kill(pid, signal.SIGTERM)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if not alive(pid):
            (state_dir() / f"{pid}.json").unlink(missing_ok=True)
            return True
        time.sleep(0.1)
    return False
