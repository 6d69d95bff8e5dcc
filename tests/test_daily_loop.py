"""The newcomer's daily loop of deploy/README.md, run as written: launch in the background,
look, teach, e-stop, view, logs, stop, ps, with no endpoint or config typed, on the secure
launch (the default: a client without the run's certificate cannot release its e-stop) and
on the plain one (``--insecure``)."""

from __future__ import annotations

import json
import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import wait_for

pytestmark = pytest.mark.multiprocess

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "deploy" / "README.md"


def newcomer_lines() -> list[list[str]]:
    """The command lines between the README's newcomer markers, comments dropped."""
    text = README.read_text()
    block = text.split("<!-- newcomer:begin -->", 1)[1].split("<!-- newcomer:end -->", 1)[0]
    lines = [ln.split("#", 1)[0].strip() for ln in block.splitlines()]
    return [shlex.split(ln) for ln in lines if ln]


def free_port() -> int:
    from episervo.launch.isolation import free_port as pick

    return pick()


class User:
    """A shell in a fresh working folder (the checkout's deploy/ beside it, as in a clone)
    with this test's own state folder."""

    def __init__(self, cwd: Path):
        self.cwd = cwd
        (cwd / "deploy").symlink_to(ROOT / "deploy")

    def argv(self, words: list[str]) -> list[str]:
        assert words[0] == "episervo", words
        return [sys.executable, "-m", "episervo.cli", *words[1:]]

    def run(self, words: list[str], timeout: float = 120.0) -> subprocess.CompletedProcess:
        r = subprocess.run(
            self.argv(words), cwd=self.cwd, capture_output=True, text=True, timeout=timeout
        )
        assert "Traceback" not in r.stderr, (words, r.stderr)
        return r

    def ok(self, words: list[str], timeout: float = 120.0) -> str:
        r = self.run(words, timeout)
        assert r.returncode == 0, (words, r.returncode, r.stdout, r.stderr)
        return r.stdout

    def status(self) -> dict:
        r = self.run(["episervo", "status", "--json"])
        return json.loads(r.stdout) if r.returncode == 0 and r.stdout.strip() else {}


def view(user: User, words: list[str]) -> None:
    """`episervo view` serves until Ctrl-C: wait until it serves, then SIGINT; it exits 0.
    (On a free port, so the test collides with nothing.)"""
    port = free_port()
    p = subprocess.Popen(
        user.argv(words) + ["--port", str(port)],
        cwd=user.cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    out: list[str] = []
    try:
        assert p.stdout is not None
        for ln in p.stdout:
            out.append(ln)
            if f"ws://127.0.0.1:{port}" in ln:
                break
        assert any(f"ws://127.0.0.1:{port}" in ln for ln in out), "".join(out)
        p.send_signal(signal.SIGINT)
        rest, _ = p.communicate(timeout=60)
        out.append(rest)
        assert p.returncode == 0, "".join(out)
        assert "Traceback" not in "".join(out)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)


#: what the plain launch (``--insecure``) runs of the sequence: the commands whose way in
#: differs from the secure launch's (the endpoint found, the e-stop that a secure launch
#: keeps to its operator, the stop); the others join the run as status does, and read what
#: the secure variant reads
PLAIN_COMMANDS = {"launch", "ps", "status", "estop", "stop"}


@pytest.mark.parametrize("how", ["secure", "plain"])
def test_the_newcomer_sequence_of_deploy_readme_runs_as_written(tmp_path, how):
    user = User(tmp_path)
    lines = newcomer_lines()
    assert [w[1] for w in lines][:2] == ["launch", "ps"], lines
    assert PLAIN_COMMANDS <= {w[1] for w in lines}, lines
    if how == "plain":
        lines = [w for w in lines if w[1] in PLAIN_COMMANDS]
    launch_line = lines[0] + (["--insecure"] if how == "plain" else [])
    out = user.ok(launch_line)
    m = re.search(r"launched robot 'sim' on (tls|tcp)/127\.0\.0\.1:(\d+)", out)
    assert m and m.group(1) == ("tls" if how == "secure" else "tcp"), out
    endpoint = f"{m.group(1)}/127.0.0.1:{m.group(2)}"
    try:
        # the nodes take a while to start on a loaded machine: wait for them as a user would
        assert wait_for(
            lambda: {"base", "camera", "tracker", "controller"} <= set(user.status()), 180, poll=1.0
        ), user.status()
        # a node started by hand finds the launch too, but not as a second controller
        r = subprocess.run(
            [sys.executable, "-m", "episervo_services.controller"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 2 and "already has a live controller" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
        for i, words in enumerate(lines[1:], start=1):
            cmd = words[1]
            if cmd == "view":
                view(user, words)
                continue
            text = user.ok(words)
            if cmd == "ps" and i == 1:
                assert "running" in text and endpoint in text, text
            elif cmd == "status":
                assert re.search(r"^controller\s", text, re.M), text
            elif cmd == "topics":
                assert "episervo/sim/base/odom" in text, text
            elif cmd == "echo":
                assert "episervo.Odometry" in text, text
            elif cmd == "hz":
                assert " Hz " in text, text
            elif cmd == "teach":
                assert "as the desired one" in text, text
            elif cmd == "estop":
                assert f"estop={'true' if words[2] == 'engage' else 'false'}" in text, text
                if how == "secure" and words[2] == "engage":
                    no_certificate_cannot_release(user, endpoint)
            elif cmd == "param" and words[2] == "list":
                assert "limits.v_max" in text, text
            elif cmd == "param" and words[2] == "set":
                assert "0.3" in text, text
            elif cmd == "logs":
                assert "started controller" in text, text
            elif cmd == "stop":
                assert text.startswith("stopped:"), text
        # the last line: the stopped run is still listed, ended
        assert re.search(r"\bended\b", text), text
    finally:
        user.run(["episervo", "stop", "--all"])


def no_certificate_cannot_release(user: User, endpoint: str) -> None:
    """The default launch is secure: a local client that dials its router without a
    certificate of the run's CA (plain TCP, or TLS with no client certificate) cannot
    release the engaged e-stop, nor publish anything."""
    port = endpoint.rpartition(":")[2]
    for ep in (f"tcp/127.0.0.1:{port}", f"tls/127.0.0.1:{port}"):
        r = user.run(["episervo", "estop", "release", "--connect", ep, "--timeout", "1"])
        assert r.returncode != 0, (ep, r.stdout, r.stderr)
    assert user.status()["base"]["estop"] is True


def test_replay_finds_an_episervo_router_by_itself(tmp_path):
    """`episervo router --detach` is listed by ps as a run of its own; `episervo replay F`
    and `episervo echo` given no endpoint both join it (replay prefers a router alone)."""
    from conftest import write_command_recording

    user = User(tmp_path)
    rec = tmp_path / "cmds.mcap"
    write_command_recording(rec, "sim", n=40)
    out = user.ok(["episervo", "router", "--detach"])
    endpoint = re.search(r"on (tcp/127\.0\.0\.1:\d+)", out).group(1)
    echo = subprocess.Popen(
        user.argv(["episervo", "echo", "base/odom", "--once", "--timeout", "120"]),
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ps = user.ok(["episervo", "ps"])
        assert endpoint in ps and "router.toml" in ps, ps
        # echo has joined once its subscriber matches: replay waits for subscribers itself
        r = user.ok(["episervo", "replay", str(rec), "--rate", "20"])
        assert "replayed" in r, r
        got, err = echo.communicate(timeout=120)
        assert echo.returncode == 0 and "episervo.Odometry" in got, (got, err)
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait(10)
        user.run(["episervo", "stop", "--all"])
    assert "ended" in user.ok(["episervo", "ps"])
