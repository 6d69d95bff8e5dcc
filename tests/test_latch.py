"""The base's e-stop latch on disk (episervo/drivers/latch.py): any reason fits, a slow disk
never stalls the control loop, a release that fails leaves "latched" behind, the SDK keeps
the latch in the robot's file by default (the example driver too, with its --param), one
base per robot and checkout holds it, and a file made late holds the record being saved."""

import errno
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from conftest import client, free_endpoint, router, wait_for
from episervo.control import Twist
from episervo.drivers import BaseDriver
from episervo.runtime import ZenohOptions

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "deploy" / "examples" / "kinematic_base_driver.py"
EP = "tcp/127.0.0.1:1"  # never dialled: the nodes here are built, not entered


class Counting(BaseDriver):
    """Counts the commands the base's loop applies."""

    def __init__(self):
        self.applied = 0

    def apply(self, twist: Twist, dt: float) -> None:
        self.applied += 1


def example_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("kinematic_base_driver", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize(
    "reason",
    ["é" * 1000, "\x00\x1f" * 2500, "😀" * 2000, "x" * 5000, "e-stop: " + "ü" * 700],
    ids=["latin", "control", "astral", "ascii", "mixed"],
)
def test_an_engage_with_any_reason_is_saved_its_reason_cut_to_fit(tmp_path, reason):
    from episervo.drivers.latch import Latch
    from episervo.drivers.state import RECORD_BYTES

    path = tmp_path / "r.latch"
    latch = Latch(path)
    assert latch.restore() == (False, "")
    assert latch.save(True, reason) is None, latch.error
    latch.close()
    again = Latch(path)
    engaged, saved = again.restore()
    again.close()
    assert engaged is True and reason.startswith(saved) and saved
    assert path.stat().st_size == RECORD_BYTES
    if saved != reason:  # cut as little as fits
        from episervo.drivers.state import fits

        assert not fits({"estop": True, "reason": reason[: len(saved) + 1]})


def test_a_release_that_fails_to_sync_leaves_latched_in_the_file(tmp_path, monkeypatch):
    """A failed fdatasync may leave "released" in the page cache (marked clean): the latched
    record is written back over it at once, so what the file reads is latched."""
    from episervo.drivers.latch import Latch

    path = tmp_path / "r.latch"
    latch = Latch(path)
    latch.restore()
    assert latch.save(True, "operator") is None

    def failing(fd):
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "fdatasync", failing)
    assert latch.save(False, "") == "e-stop state cannot be saved: Input/output error"
    assert json.loads(path.read_bytes()) == {"estop": True, "reason": "operator"}
    latch.close()


def test_a_file_made_by_a_save_holds_that_record_from_the_start(tmp_path, monkeypatch):
    """When the latch file cannot be made at start (latched, cannot be saved) and a later
    engage makes it, the file is made holding the engage: a crash before any further write
    finds it latched, never "released"."""
    from episervo.drivers.latch import Latch
    from episervo.drivers.state import RecordFile

    blocked = tmp_path / "latch"
    blocked.write_text("")  # a file where the folder should be: the latch cannot be made
    latch = Latch(blocked / "r.latch")
    engaged, why = latch.restore()
    assert engaged and why.startswith("e-stop state cannot be saved: ")
    blocked.unlink()  # the folder can be made now

    def crash(self, record, sync):  # the base dies before its write
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(RecordFile, "write", crash)
    latch.save(True, "operator")
    latch.close()
    monkeypatch.undo()
    again = Latch(blocked / "r.latch")
    assert again.restore() == (True, "operator")
    again.close()


def test_the_sdk_keeps_the_latch_in_the_robots_file_by_default(tmp_path):
    """BaseNode without latch_path (a real driver's way) keeps the latch in the robot's
    file in this checkout's state folder, and a restarted base comes up latched; "none"
    keeps it in memory only. The example driver does so too and applies --param."""
    from episervo.drivers import BaseNode
    from episervo.drivers.latch import default_latch_path
    from episervo.errors import ConfigError
    from episervo.runtime.options import zenoh_options
    from episervo.runtime.runs import state_root

    assert default_latch_path("r1") == state_root() / "latch" / "r1.latch"
    # the robot on its router: the same name on another router is another robot
    assert default_latch_path("r1", EP) == state_root() / "latch" / "r1@127.0.0.1-1.latch"
    node = BaseNode(Counting(), ZenohOptions(connect=(EP,), robot="r1"))
    assert node.latch is not None and node.latch.path == default_latch_path("r1", EP)
    node.estop.engage("operator")
    node.close_files()
    none = BaseNode(Counting(), ZenohOptions(connect=(EP,), robot="r1"), latch_path="none")
    assert none.latch is None

    mod = example_module()
    args = mod.parser().parse_args(["--robot", "r1", "--connect", EP, "--param", "timeout_s=2.5"])
    base = mod.make(args, zenoh_options(args), threading.Event())
    try:
        assert base.guard.config.timeout_s == 2.5  # the launch file's [process.params]
        assert base.latch is not None and base.latch.path == default_latch_path("r1", EP)
        assert base.guard.estopped and base.guard.estop_reason == "operator"  # restarted
    finally:
        base.close_files()
    bad = mod.parser().parse_args(["--robot", "r1", "--connect", EP, "--param", "timeout=2.5"])
    with pytest.raises(ConfigError, match="timeout"):
        mod.make(bad, zenoh_options(bad), threading.Event())


@pytest.mark.multiprocess
def test_a_second_base_of_the_robot_refuses_to_start_naming_the_file_and_holder(tmp_path):
    """One base per robot (on its router) and checkout holds the latch file (flock, for its
    lifetime): a second one, in this process or another, refuses in one line naming the file
    and the holder's pid; once the first ends, a base starts again."""
    from episervo.drivers import BaseNode
    from episervo.drivers.latch import default_latch_path
    from episervo.errors import ConfigError
    from episervo.runtime.runs import state_root

    path = default_latch_path("sim", EP)
    assert path.parent == state_root() / "latch"  # this checkout's, not every one's

    def base():
        return BaseNode(Counting(), ZenohOptions(connect=(EP,), robot="sim"))

    first = base()
    try:
        with pytest.raises(ConfigError) as refused:
            base()
        msg = str(refused.value)
        assert str(path) in msg and "\n" not in msg, msg
        assert "pid" not in msg or f"pid {os.getpid()}" in msg, msg
        other = subprocess.run(  # the simulated base, its latch by default
            [sys.executable, "-m", "episervo_services.base", "--robot", "sim", "--connect", EP],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=120,
        )
        lines = other.stderr.strip().splitlines()
        assert other.returncode == 2 and len(lines) == 1, other.stderr
        assert str(path) in lines[0] and "held by another base" in lines[0], lines
        assert "pid" not in lines[0] or f"pid {os.getpid()}" in lines[0], lines
    finally:
        first.close_files()
    base().close_files()  # free again


@pytest.mark.multiprocess
def test_a_slow_disk_never_stalls_the_control_loop(tmp_path, monkeypatch):
    """The latch's sync (and the pose state's write) held up by the disk: the realtime loop
    goes on applying. An engage is in force at once, a release only once saved; repeats
    that change nothing save nothing."""
    from episervo.drivers import BaseNode
    from episervo.drivers.state import RecordFile
    from episervo.messages import EstopMsg, OdometryMsg

    gate, syncing = threading.Event(), threading.Event()
    syncs: list[int] = []
    real_sync, real_write = os.fdatasync, RecordFile.write
    state = tmp_path / "base.state.json"

    def slow_sync(fd):
        syncs.append(fd)
        syncing.set()
        gate.wait(60)  # bounded: the finally below lets it go
        real_sync(fd)

    def slow_write(self, record, sync):
        if self.path == state:
            gate.wait(60)
        real_write(self, record, sync)

    ep = free_endpoint()
    driver, odom = Counting(), []
    with router(ep), client(ep) as c:
        c.subscribe(c.keys.odom, OdometryMsg, odom.append)
        engage, release = c.publisher(c.keys.estop_engage), c.publisher(c.keys.estop_release)
        node = BaseNode(
            driver,
            ZenohOptions(connect=(ep,)),
            rate_hz=100.0,
            latch_path=str(tmp_path / "r.latch"),
            state_path=str(state),
        )
        th = threading.Thread(target=lambda: node.__enter__().run(), daemon=True)
        try:
            monkeypatch.setattr(RecordFile, "write", slow_write)
            monkeypatch.setattr(os, "fdatasync", slow_sync)
            th.start()
            assert c.wait_matched([engage, release], 10)

            def goes_on() -> bool:
                n = driver.applied
                return wait_for(lambda: driver.applied > n + 20, 20)

            engage.put(EstopMsg(0.0, True, "slow disk"))
            assert syncing.wait(20), "the engage was never saved"
            assert node.guard.estopped  # in force at once, the save still under way
            assert goes_on(), "the control loop stalled on the latch's sync"
            assert wait_for(lambda: bool(odom) and odom[-1].estop, 10)
            for _ in range(3):
                engage.put(EstopMsg(0.0, True, "slow disk"))  # as `episervo estop` resends
            gate.set()
            assert wait_for(lambda: node.counters.get("estop_engaged") == 4, 10)
            gate.clear()
            syncing.clear()
            release.put(EstopMsg(0.0, False))
            assert syncing.wait(20), "the release was never saved"
            assert goes_on(), "the control loop stalled on the latch's sync"
            assert node.guard.estopped and odom[-1].estop  # released only once saved
            gate.set()
            assert wait_for(lambda: not odom[-1].estop, 10)
            release.put(EstopMsg(0.0, False))  # released already: nothing to save
            n = len(odom)
            assert wait_for(lambda: len(odom) > n + 5, 10)
            assert len(syncs) == 2, syncs  # the engage and the release, once each
        finally:
            gate.set()
            node.stop.set()
            th.join(10)
            node.__exit__(None, None, None)
