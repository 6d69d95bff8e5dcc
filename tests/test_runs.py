"""The run list and discovery, on records made by hand: a reused pid is not a live launch, a
refused launch does not end the one it refused, a running launch is never forgotten, a
damaged record is, and the tools pick the robot's launch before a router alone."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from episervo.launch.background import stop
from episervo.runtime import runs
from episervo.runtime.discovery import NoLaunchFound, find_launch

pytestmark = pytest.mark.multiprocess


def record(tmp_path, name: str, **kw) -> dict:
    run = tmp_path / name
    run.mkdir(exist_ok=True)
    rec = runs.new_record(run, str(tmp_path / "x.toml"), "sim", f"tcp/127.0.0.1:{1000 + len(name)}")
    rec.update(kw)
    runs.write_record(rec)
    return rec


@pytest.fixture
def sleeper():
    p = subprocess.Popen([sys.executable, "-c", "import signal; signal.pause()"])
    yield p
    p.kill()
    p.wait(10)


def test_a_pid_reused_by_another_process_is_neither_live_nor_signalled(tmp_path, sleeper):
    rec = record(tmp_path, "old", pid=sleeper.pid, pid_id="another-boot:1")
    (got,) = [r for r in runs.records() if r["id"] == "old"]
    assert got["state"] == "died"
    assert stop(rec, timeout=1.0) is True
    assert sleeper.poll() is None  # the unrelated process was not touched
    rec = record(tmp_path, "now", pid=sleeper.pid, pid_id=runs.process_identity(sleeper.pid))
    assert [r["state"] for r in runs.records() if r["id"] == "now"] == ["running"]


def test_a_refused_launch_leaves_the_running_launchs_record_alone(tmp_path, sleeper):
    import json

    from episervo.launch import launch

    rec = record(tmp_path, "busy", pid=sleeper.pid, pid_id=runs.process_identity(sleeper.pid))
    (tmp_path / "busy" / "launch.json").write_text(
        json.dumps({"pid": sleeper.pid, "pid_id": rec["pid_id"]})
    )
    lf = tmp_path / "x.toml"
    lf.write_text(
        '[launch]\nrobot = "sim"\n[[process]]\nname = "router"\nrole = "router"\n'
        'module = "episervo_services.router"\nargs = ["--listen", "{connect}"]\n'
    )
    assert launch(str(lf), out=str(tmp_path / "busy"), quiet=True, insecure=True) == 4
    (got,) = [r for r in runs.records() if r["id"] == "busy"]
    assert got["state"] == "running" and got["pid"] == sleeper.pid


def test_running_launches_are_never_forgotten_damaged_records_are(tmp_path):
    me = {"pid": os.getpid(), "pid_id": runs.process_identity(os.getpid())}
    record(tmp_path, "ancient", started=1.0, **me)
    for i in range(runs.KEEP + 5):
        record(tmp_path, f"ended{i:03d}", state="ended", started=time.time() - i)
    (runs.runs_dir() / "junk.json").write_text("{}")
    got = runs.records()
    assert "ancient" in {r["id"] for r in got}
    assert sum(r["state"] == "ended" for r in got) == runs.KEEP
    assert not (runs.runs_dir() / "junk.json").exists()


def test_tools_take_the_robot_before_a_router_and_replay_only_a_router(tmp_path):
    me = {"pid": os.getpid(), "pid_id": runs.process_identity(os.getpid())}
    record(tmp_path, "robot", started=time.time() - 10, **me)
    with pytest.raises(NoLaunchFound, match="episervo router"):
        find_launch(prefer="router")
    record(tmp_path, "router", kind="router", started=time.time(), **me)
    assert find_launch()["id"] == "robot"  # the newer router alone does not take e-stops
    assert find_launch(prefer="router")["id"] == "router"
    assert find_launch(run=str(tmp_path / "router"))["id"] == "router"
