"""Run many command lines of episervo quickly, each as its own process: this driver imports
the project once, then forks one child per command line (``episervo ARGS`` through
``episervo.cli.main.main``, or ``python -m MODULE ARGS``), with its own stdout (a file, or a
pipe whose reading end is already closed: a broken pipe), stderr (a file), environment and
working folder. A child ends as a real program does (``sys.exit``, the interpreter's
finalization, an uncaught exception's traceback on stderr), so what a user would see is what
the test reads.

    python tests/forked_cli.py JOBS.json RESULTS.json

JOBS: a list of {"argv": [...], "module": null or "episervo_services.x", "stdout": "file",
"closed" or "full" (/dev/full), "env": {...}, "cwd": "...", "timeout": seconds}. RESULTS:
the same list with "rc" (None: killed at its timeout), "stdout", "stderr" and "elapsed_s"
added. At most ``EPISERVO_TEST_FORKS`` (default 6) children run at once; the driver waits
for them on pidfds, never by sleeping."""

from __future__ import annotations

import json
import os
import runpy
import select
import signal
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def child(job: dict, out_path: str, err_path: str) -> None:
    """In the forked child: set up its files and run the command line; never returns."""
    err = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    if job.get("stdout") == "closed":
        r, w = os.pipe()
        os.close(r)  # every write to stdout is now EPIPE
        out = w
    elif job.get("stdout") == "full":
        out = os.open("/dev/full", os.O_WRONLY)  # every write is ENOSPC: a full disk
    else:
        out = os.open(out_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(out, 1)
    os.dup2(err, 2)
    os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
    os.environ.update(job.get("env", {}))
    os.chdir(job.get("cwd") or os.getcwd())
    os.setpgid(0, 0)  # its own group: killed with its children at its timeout
    if job.get("module"):
        sys.argv = [job["module"], *job["argv"]]
        runpy.run_module(job["module"], run_name="__main__", alter_sys=True)
        sys.exit(0)
    from episervo.cli.main import main

    sys.argv = ["episervo", *job["argv"]]
    sys.exit(main(list(job["argv"])))


def run(jobs: list[dict], forks: int) -> list[dict]:
    tmp = tempfile.mkdtemp(prefix="forked-cli-")
    results: list[dict] = [dict(j) for j in jobs]
    running: dict[int, tuple[int, int, float]] = {}  # pidfd -> (job index, pid, started)
    todo = list(range(len(jobs)))
    while todo or running:
        while todo and len(running) < forks:
            i = todo.pop(0)
            out_path, err_path = f"{tmp}/{i}.out", f"{tmp}/{i}.err"
            results[i].update(out_path=out_path, err_path=err_path)
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                child(jobs[i], out_path, err_path)
                sys.exit(98)  # not reached
            running[os.pidfd_open(pid)] = (i, pid, time.monotonic())
        now = time.monotonic()
        deadline = min(t0 + jobs[i].get("timeout", 60) for i, _, t0 in running.values())
        ready, _, _ = select.select(list(running), [], [], max(0.0, deadline - now))
        now = time.monotonic()
        for fd in list(running):
            i, pid, t0 = running[fd]
            timed_out = fd not in ready and now >= t0 + jobs[i].get("timeout", 60)
            if fd not in ready and not timed_out:
                continue
            if timed_out:
                try:
                    os.killpg(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            _, status = os.waitpid(pid, 0)
            os.close(fd)
            del running[fd]
            r = results[i]
            r["rc"] = None if timed_out else os.waitstatus_to_exitcode(status)
            r["elapsed_s"] = now - t0
            r["stdout"] = (
                Path(r["out_path"]).read_text(errors="replace")
                if Path(r["out_path"]).exists()
                else ""
            )
            r["stderr"] = Path(r["err_path"]).read_text(errors="replace")
    return results


def main() -> int:
    jobs = json.loads(Path(sys.argv[1]).read_text())
    import episervo.cli.main  # noqa: F401  (imported once, before any fork)

    results = run(jobs, int(os.environ.get("EPISERVO_TEST_FORKS", "6")))
    Path(sys.argv[2]).write_text(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
