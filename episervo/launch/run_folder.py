"""A launch's run folder and its record in this checkout's run list
(:mod:`episervo.runtime.runs`): the default folder name, the live launch that may own a
folder already, the files a re-used folder starts without, and the record's end (state,
verdict, exit status)."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from ..runtime.runs import update_record


def default_run_dir(path: str | Path, now: float | None = None) -> Path:
    """``runs/<local time>-<launch file's name>/`` under the working folder (a second
    launch in the same second gets ``-2``, ``-3``...)."""
    stamp = time.strftime("%Y-%m-%dT%H-%M-%S", time.localtime(now))
    base = Path("runs") / f"{stamp}-{Path(path).stem}"
    run, n = base, 1
    while run.exists():
        n += 1
        run = base.with_name(f"{base.name}-{n}")
    return run


def run_owner(run: Path) -> int | None:
    """The pid of a live launch that uses ``run`` (its launch.json), else None."""
    from ..runtime.runs import same_process

    try:
        own = json.loads((run / "launch.json").read_text())
        pid = int(own["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return pid if pid != os.getpid() and same_process(pid, own.get("pid_id")) else None


def clear_previous(run: Path) -> None:
    """A re-used run folder: only this launch's counters, and a fresh start for the nodes'
    restart state (``*.state.json`` lives as long as a launch; a robot's latch that must
    outlive launches is kept outside the run folder)."""
    for old in [*run.glob("*.counters.json"), *run.glob("*.state.json"), *run.glob("metrics.json")]:
        old.unlink()


def record_end(run: Path, rc: int | None) -> None:
    """The run's record says how it ended (its verdict from summary.json or metrics.json)."""
    verdict = None
    for name in ("metrics.json", "summary.json"):
        try:
            verdict = json.loads((run / name).read_text()).get("verdict")
        except (OSError, ValueError, AttributeError):
            continue
        if verdict:
            break
    try:  # only the record this launcher wrote (a refused launch must not end another's)
        update_record(
            run, only_pid=os.getpid(), state="ended", ended=time.time(), verdict=verdict, rc=rc
        )
    except OSError as exc:
        print(f"could not update the run list for {run}: {exc}", file=sys.stderr)
