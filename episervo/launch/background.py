"""Launches in the background, in the manner of dora: ``episervo launch --detach``,
``episervo logs [NAME]``, ``episervo stop`` and ``episervo ps``.

A detached launch is the same ``episervo launch`` in its own session, its console going to
``{run}/launch.log``. Every launch, detached or not, keeps its record in this checkout's run
list (:mod:`episervo.runtime.runs`): ``ps`` lists them, ``logs`` and ``stop`` find the newest
one, or the one named by its run id, run folder or robot, running or ended."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from ..errors import ConfigError
from ..runtime.runs import alive, records, runs_dir, same_process
from .launcher import default_run_dir

#: how long ``--detach`` waits for the launch to take its endpoint (it says so if it waits
#: in vain; the launch goes on)
DETACH_WAIT_S = 60.0


def detach(
    file: str, out: str | None, record: str | None, extra: Sequence[str] = ()
) -> tuple[subprocess.Popen, Path]:
    """Start ``episervo launch file`` in the background (``extra``: more arguments of it);
    returns the process and its run folder."""
    run = Path(out) if out else default_run_dir(file)
    run.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "episervo.cli", "launch", str(file), "--out", str(run)]
    if record:
        argv += ["--record", record]
    argv += [*extra, "--detached-child"]
    with open(run / "launch.log", "ab") as log:
        proc = subprocess.Popen(
            argv,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    return proc, run.resolve()


def wait_started(proc: subprocess.Popen, run: Path, timeout: float = DETACH_WAIT_S) -> dict | None:
    """The record of the detached launch once it has taken its endpoint, or None if it
    exited first (or did not within ``timeout``)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        for rec in records():
            if Path(rec["run"]) == run and rec.get("pid") == proc.pid:
                return rec
        time.sleep(0.1)
    return None


def find(name: str | None, live_only: bool = False) -> dict:
    """The run named by ``name`` (its id, run folder or robot), else the newest (the newest
    live one when ``live_only``). ConfigError names what there is."""
    recs = records()
    if name is not None:
        p = Path(name).resolve()
        hits = [r for r in recs if r["id"] == name or Path(r["run"]) == p or r.get("robot") == name]
        hits.sort(key=lambda r: (r["state"] == "running", r["started"]), reverse=True)
        if hits:
            return hits[0]
        if (p / "launch.json").is_file():  # a run of another checkout, or from before the list
            return _from_run_folder(p)
        raise ConfigError(
            f"no run {name!r} in this checkout's run list; `episervo ps` lists them "
            f"({len(recs)} runs)"
        )
    pool = [r for r in recs if r["state"] == "running"] if live_only else recs
    if not pool:
        raise ConfigError(
            ("no launch is running" if live_only else "no runs yet in this checkout")
            + " (start one with `episervo launch deploy/sim.toml --detach`; `episervo ps -a` "
            "lists the runs)"
        )
    return pool[0]


def _from_run_folder(p: Path) -> dict:
    """A record made from a run folder's own launch.json (its launcher's pid)."""
    import json

    try:
        own = json.loads((p / "launch.json").read_text())
        pid = int(own["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        own, pid = {}, None
    live = pid is not None and same_process(pid, own.get("pid_id"))
    return {
        "id": p.name,
        "run": str(p),
        "pid": pid if live else None,
        "pid_id": own.get("pid_id"),
        "state": "running" if live else "ended",
        "robot": own.get("robot"),
        "verdict": None,
    }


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
    if not same_process(pid, rec.get("pid_id")):
        return True  # gone, or its pid now names another process: never signal that one
    os.kill(pid, signal.SIGTERM)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if not alive(pid):
            return True
        time.sleep(0.1)
    return False


def list_dir() -> Path:
    """Where this checkout's run list is kept (for ``ps``'s footer)."""
    return runs_dir()
