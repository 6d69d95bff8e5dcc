"""A full disk: the run folder on a small file system of its own, filled to the last byte.
The e-stop latch holds, the base resumes where it was, and the launcher, the judge and the
nodes finish their files or say in one line which one they could not write; no traceback.

Needs root (a tmpfs mount, else a loop device); skipped with the reason otherwise."""

import errno
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import client, status_of, wait_for
from test_services import connect_of, launch_file

pytestmark = pytest.mark.multiprocess

ROOT = Path(__file__).resolve().parents[1]


def _run(*cmd: str) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True)


@pytest.fixture
def small_fs(tmp_path):
    """A folder on a file system of its own, 48 MB: a tmpfs, else an ext4 loop device;
    unmounted at the end whatever happened."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    tried = _run("mount", "-t", "tmpfs", "-o", "size=48m,mode=0755", "tmpfs", str(mnt))
    if tried.returncode != 0:
        img = tmp_path / "small.img"
        with open(img, "wb") as f:
            f.truncate(48 << 20)
        mk = _run("mkfs.ext4", "-q", "-m", "0", "-F", str(img))
        loop = _run("mount", "-o", "loop", str(img), str(mnt)) if mk.returncode == 0 else mk
        if loop.returncode != 0:
            pytest.skip(
                f"cannot mount a small file system (tmpfs: {tried.stderr.strip()}; loop "
                f"device: {loop.stderr.strip()}); needs root"
            )
    try:
        yield mnt
    finally:
        if _run("umount", str(mnt)).returncode != 0:
            _run("umount", "-l", str(mnt))  # still busy (a process being killed): lazily


def fill(folder: Path) -> Path:
    """Fill the file system of ``folder`` to the last byte (a filler file, written in ever
    smaller pieces until even one byte is refused)."""
    filler = folder / "filler"
    with open(filler, "ab", buffering=0) as f:
        for size in (1 << 20, 1 << 16, 1 << 12, 1 << 8, 1):
            while True:
                try:
                    f.write(b"\0" * size)
                except OSError as exc:
                    assert exc.errno == errno.ENOSPC, exc
                    break
    return filler


def test_files_on_a_full_disk(small_fs):
    """The primitives: a record file made before the disk filled is rewritten in place; one
    that cannot be made reads as latched; a JSON file is written whole or not at all, and
    its failure is one line."""
    from episervo.drivers.latch import Latch
    from episervo.drivers.state import RECORD_BYTES, RecordFile
    from episervo.runtime.files import save_json

    early = RecordFile(small_fs / "early.latch")
    (small_fs / "metrics.json").write_text('{"old": 1}\n')
    fill(small_fs)
    for i in range(20):  # a change needs no new block
        early.write({"estop": i % 2 == 0, "reason": "x" * 900}, sync=True)
    assert early.read() == {"estop": False, "reason": "x" * 900}
    assert (small_fs / "early.latch").stat().st_size == RECORD_BYTES
    engaged, why = Latch(small_fs / "late.latch").restore()
    assert engaged and why.startswith("e-stop state cannot be saved: No space left on device")
    said: list[str] = []
    assert not save_json(small_fs / "metrics.json", {"new": "x" * 100_000}, said.append)
    assert said == [f"could not write {small_fs / 'metrics.json'}: No space left on device"]
    assert json.loads((small_fs / "metrics.json").read_text()) == {"old": 1}  # kept whole
    assert sorted(p.name for p in small_fs.iterdir()) == ["early.latch", "filler", "metrics.json"]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.slow
def test_a_full_run_folder_keeps_the_latch_and_the_pose_and_says_what_it_could_not_write(
    tmp_path, small_fs
):
    """The lockstep simulation with a recording, its run folder on a small file system,
    filled while the robot drives. Then the e-stop is engaged and the base SIGKILLed: the
    launcher restarts it, and it comes back latched, at its pose. The launch, stopped, ends
    with each file written whole or named in one line, `could not write PATH: No space
    left on device`, and no traceback in the launcher's console or any node's log."""
    from episervo.drivers.latch import default_latch_path
    from episervo.messages import OdometryMsg
    from episervo.runtime import ZenohOptions
    from episervo_services.tools import estop

    path = launch_file(tmp_path, "full.toml")
    run = small_fs
    launcher = subprocess.Popen(
        [sys.executable, "-m", "episervo.cli", "launch", str(path), "--out", str(run)]
        + ["--insecure", "--record", str(run / "session.mcap")],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
    )
    reason = "full-disk test"
    try:
        connect = connect_of(run, 120)
        robot = json.loads((run / "launch.json").read_text())["robot"]
        odom: list[OdometryMsg] = []
        with client(connect, robot) as c:
            c.subscribe(c.keys.odom, OdometryMsg, odom.append)

            def moving() -> bool:
                m = odom[-1] if odom else None
                return m is not None and math.hypot(m.vx, m.vy) + abs(m.omega) > 0.01

            assert wait_for(moving, 300), "the robot never moved"
            fill(run)
            opt = ZenohOptions(connect=(connect,), robot=robot)
            ack, _ = estop(opt, True, reason, timeout=20)
            assert ack is not None and ack.estop, "no base confirmed the e-stop"
            n = len(odom)
            assert wait_for(lambda: len(odom) > n + 5, 60), "the base stopped stepping"
            last = odom[-1]
            first = odom[0]
            assert (last.x, last.y, last.theta) != (first.x, first.y, first.theta)  # it moved
            old = status_of(c, "base", 10)
            assert old["estop"] and old["latch"]["error"] is None, old
            os.kill(old["pid"], signal.SIGKILL)
            assert wait_for(lambda: not _pid_alive(old["pid"]), 10)
            n_kill = len(odom)
            new: dict = {}

            def restarted() -> bool:
                new.update(status_of(c, "base", 2))
                return new.get("pid") not in (None, old["pid"])

            assert wait_for(restarted, 120, poll=0.5), "the base was not restarted"
            assert wait_for(lambda: len(odom) > n_kill + 5, 60), "the new base does not step"
            after = odom[n_kill:]
            # latched, and where it was: not a hair moved, whatever the controller sends
            assert all(m.estop and m.estop_reason == reason for m in after), after[-1]
            assert all((m.x, m.y, m.theta) == (last.x, last.y, last.theta) for m in after)
            assert new["estop"] and new["estop_reason"] == reason, new
            assert new["seq"] >= last.seq - 1, (new["seq"], last.seq)  # lockstep goes on
            assert new["counters"].get("estop_restored") == 1, new["counters"]
        assert json.loads(default_latch_path(robot, connect).read_text())["estop"] is True
    finally:
        if launcher.poll() is None:
            launcher.send_signal(signal.SIGTERM)
        try:
            console, _ = launcher.communicate(timeout=180)
        except subprocess.TimeoutExpired:
            launcher.kill()
            console, _ = launcher.communicate(timeout=30)
    print(console[-3000:])
    assert "Traceback" not in console, console
    lines = console.splitlines()

    def said(name: str) -> int:
        want = f"could not write {run / name}: No space left on device"
        return sum(ln.endswith(want) for ln in lines)

    # pids.json: written at start, rewritten at the restart (refused: said, the old kept
    # whole); summary.json at the end; each either whole or said once
    assert said("pids.json") == 1, console
    for name in ("pids.json", "summary.json", "metrics.json", "launch.json"):
        p = run / name
        if p.exists():
            json.loads(p.read_text())  # whole, never empty or half
        assert p.exists() or said(name) == 1 or name == "metrics.json", (name, console)
        assert said(name) <= 1, (name, console)
    for log in run.glob("*.log"):
        text = log.read_text(errors="replace")
        assert "Traceback" not in text and "Logging error" not in text, f"{log}:\n{text}"
    assert not [p.name for p in run.iterdir() if ".tmp" in p.name]  # no half files left
