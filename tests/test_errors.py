"""Errors in one line, never a traceback: every command of ``episervo`` (enumerated from its
parser, so a new command is covered without touching this file) with a bad flag, a missing
file, a folder, a binary file, its stdout closed, and -- for a command that talks to a robot
-- no router at its endpoint; every node program (``python -m episervo_services.X``); the
launch-file value checks; Zenoh's errors; ``echo`` of a misspelt key.

The command lines run in ``tests/forked_cli.py`` (the project imported once, one forked
process per command line), several at once, each bounded in time."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from conftest import free_endpoint, odometry, router, write_command_recording
from episervo.cli.completion_cmds import full_parser, leaf_parsers, path_kind
from episervo.program.exits import EXIT_BROKEN_PIPE, EXIT_USAGE

pytestmark = pytest.mark.multiprocess

ROOT = Path(__file__).resolve().parents[1]
#: what a bad input may exit with (README, "Exit status"): 2 a bad argument or input file,
#: 1 the work could not be done (an unreadable recording, no router)
BAD_INPUT = (1, 2)
#: commands that must not start anything real here, whatever the test gives them
SAFE_ARGS = {("view",): ["--port", "0"]}
#: commands that serve until stopped and wait for their router by design (the live view
#: fills once the router comes): no "no router" case
WAIT_FOR_ROUTER = {("view",)}
#: commands that read the keyboard: with no terminal on stdin (as here) they say so before
#: they look for a router
NEEDS_A_TERMINAL = {("teleop",)}
#: a log line of a node (logging's format in episervo.runtime.entry)
_LOG_LINE = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+ \S+ (DEBUG|INFO|WARNING) ")


def node_modules() -> list[str]:
    """Every node program: a module of services/ or sim/ that runs ``entry()`` as __main__."""
    out = []
    for folder, package in (("services", "episervo_services"), ("sim", "episervo_sim")):
        for f in sorted((ROOT / folder).glob("*.py")):
            if "raise SystemExit(entry())" in f.read_text():
                out.append(f"{package}.{f.stem}")
    return out


def fill(parser, tmp: Path, path_values: dict[str, str] | None = None) -> list[str]:
    """Arguments for every required positional and option of ``parser``: a choice, a path
    (``path_values`` by dest, else a fresh path under tmp that does not exist), else "x"."""
    path_values = path_values or {}
    args: list[str] = []
    for a in parser._actions:
        positional = not a.option_strings
        if not ((positional and a.nargs not in ("?", "*")) or a.required):
            continue
        if a.choices is not None:
            value = str(next(iter(a.choices)))
        elif path_kind(a) is not None:
            value = path_values.get(a.dest, str(tmp / "fresh" / a.dest))
        else:
            value = "x"
        args += [value] if positional else [a.option_strings[0], value]
    return args


def problem_lines(stderr: str) -> list[str]:
    """What a person reads as the error: stderr without a node's informational log lines."""
    return [ln for ln in stderr.splitlines() if ln.strip() and not _LOG_LINE.match(ln)]


class Jobs:
    """The command lines of the test and what each must give."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.env = {
            "XDG_STATE_HOME": str(tmp / "state"),  # no launch of this user is found
            "EPISERVO_DEBUG": "",
            "OPENBLAS_NUM_THREADS": "1",
            "PYTHONPATH": str(ROOT),
        }
        self.jobs: list[dict] = []

    def add(self, kind: str, argv: list[str], module: str | None = None, **kw) -> None:
        job = {"kind": kind, "argv": argv, "module": module, "env": self.env, "cwd": str(self.tmp)}
        job.update(kw)
        job.setdefault("timeout", 60)
        self.jobs.append(job)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("errors")
    missing = tmp / "no-such-folder" / "nope"
    folder = tmp / "a-folder"
    folder.mkdir()
    binary = tmp / "binary.bin"
    binary.write_bytes(bytes(range(256)) * 8 + os.urandom(2048))
    bad_paths = {"a missing file": missing, "a folder": folder, "a binary file": binary}
    recording = tmp / "ok.mcap"
    write_command_recording(recording, "sim", n=200)
    calibration = ROOT / "sim" / "scenarios" / "calibrations" / "omnidir-distorted.yaml"

    j = Jobs(tmp)
    for words, p in leaf_parsers(full_parser()):
        w = list(words)
        extra = SAFE_ARGS.get(words, [])
        j.add("bad flag", [*w, "--bogus-flag"])
        j.add("help to a closed stdout", [*w, "--help"], stdout="closed")
        inputs = [
            a
            for a in p._actions
            if not a.option_strings and path_kind(a) == "file" and a.nargs not in ("?", "*")
        ]
        opts = {s for a in p._actions for s in a.option_strings}
        for what, bad in bad_paths.items():
            if inputs:  # the command's input file
                argv = [*w, *fill(p, tmp, {inputs[0].dest: str(bad)}), *extra]
                j.add(f"input file is {what}", argv)
            if "--config" in opts and not inputs:  # the Zenoh configuration of a tool
                argv = [*w, *fill(p, tmp), "--config", str(bad), *extra]
                j.add(f"--config is {what}", argv, expect="config")
        if words in NEEDS_A_TERMINAL:
            j.add("no terminal", [*w, *fill(p, tmp), "--connect", free_endpoint(), *extra])
        elif "--connect" in opts and not inputs and words not in WAIT_FOR_ROUTER:
            # no router there: one line, not 13 s and a Rust source file
            argv = [*w, *fill(p, tmp), "--connect", free_endpoint(), *extra]
            argv += ["--timeout", "1"] if "--timeout" in opts else []
            j.add("no router", argv)
    # real output into a closed pipe: quiet, exit status 141
    for argv in (
        ["info", str(recording)],
        ["info", str(recording), "--json"],
        ["calib", "show", str(calibration), "--size", "640x640"],
        ["completion", "bash"],
        ["schemas", "--out", str(tmp / "schemas"), "--doc", ""],
    ):
        j.add("output to a closed stdout", argv, stdout="closed")
        j.add("output to a full disk", argv, stdout="full")
    for m in node_modules():
        j.add("bad flag", ["--bogus-flag"], module=m)
        j.add("help to a closed stdout", ["--help"], module=m, stdout="closed")
        j.add("node: --config is a binary file", ["--config", str(binary)], module=m)

    jobs_file, out_file = tmp / "jobs.json", tmp / "results.json"
    # the ones that wait for a router first: they overlap with all the others
    jobs_file.write_text(json.dumps(sorted(j.jobs, key=lambda job: job["kind"] != "no router")))
    # bounded: every job has its own timeout, and the whole run this one
    subprocess.run(
        [sys.executable, str(ROOT / "tests" / "forked_cli.py"), str(jobs_file), str(out_file)],
        check=True,
        timeout=600,
        cwd=tmp,
        env=dict(os.environ, EPISERVO_TEST_FORKS="12"),
    )
    return json.loads(out_file.read_text())


def who(r: dict) -> str:
    return f"{r['module'] or 'episervo'} {' '.join(r['argv'])} ({r['kind']})"


def check(results: list[dict], kinds: tuple[str, ...], test) -> int:
    """Run ``test(result) -> problem or None`` over the results of ``kinds``; fail naming
    every command line that had a problem. Returns how many were checked."""
    chosen = [r for r in results if r["kind"] in kinds or r["kind"].startswith(kinds)]
    bad = []
    for r in chosen:
        why = "a traceback" if "Traceback" in r["stderr"] else test(r)
        if r["rc"] is None:
            why = f"still running after {r['timeout']} s"
        if why:
            bad.append(f"{who(r)}: {why}; rc {r['rc']}; stderr: {r['stderr'][-600:]!r}")
    assert not bad, f"{len(bad)} of {len(chosen)}:\n" + "\n".join(bad)
    return len(chosen)


def test_every_command_refuses_a_bad_flag_in_one_line(results):
    def test(r):
        lines = problem_lines(r["stderr"])
        if r["rc"] != EXIT_USAGE:
            return f"exit status {r['rc']}, expected {EXIT_USAGE}"
        if len(lines) != 1 or "error:" not in lines[0] or "--help')" not in lines[0]:
            return "not one line ending in (try '... --help')"
        if "unrecognized arguments: --bogus-flag" not in lines[0] and "required" not in lines[0]:
            return "does not name the bad flag (or the missing argument)"
        return None

    n = check(results, ("bad flag",), test)
    assert n >= 40  # every command and node program (a count that an empty list would fail)


def test_every_input_file_that_is_missing_a_folder_or_binary_gives_one_line(results):
    def test(r):
        lines = problem_lines(r["stderr"])
        if r["rc"] not in BAD_INPUT:
            return f"exit status {r['rc']}, expected one of {BAD_INPUT}"
        if len(lines) != 1:
            return f"{len(lines)} lines"
        if r.get("expect") == "config" and "binary" in r["kind"] and "Zenoh" not in lines[0]:
            return "a bad Zenoh configuration not named as one"
        return None

    n = check(results, ("input file is", "--config is", "node: --config"), test)
    assert n >= 3 * 15


def test_a_command_with_no_router_says_so_in_one_line(results):
    def test(r):
        lines = problem_lines(r["stderr"])
        if r["rc"] != 1:
            return f"exit status {r['rc']}, expected 1"
        if not lines or "cannot reach a Zenoh router" not in lines[-1]:
            return "no 'cannot reach a Zenoh router'"
        if ".rs:" in r["stderr"] or len(lines) != 1:
            return "not one line (or a Rust source file named)"
        return None

    assert check(results, ("no router",), test) >= 8


def test_a_command_that_reads_the_keyboard_says_in_one_line_that_it_needs_a_terminal(results):
    def test(r):
        lines = problem_lines(r["stderr"])
        if r["rc"] != EXIT_USAGE:
            return f"exit status {r['rc']}, expected {EXIT_USAGE}"
        if len(lines) != 1 or "needs a terminal" not in lines[0]:
            return "not one line saying it needs a terminal"
        return None

    assert check(results, ("no terminal",), test) == len(NEEDS_A_TERMINAL)


def test_a_closed_stdout_ends_quietly(results):
    def test(r):
        if r["kind"] == "output to a closed stdout" and r["rc"] != EXIT_BROKEN_PIPE:
            return f"exit status {r['rc']}, expected {EXIT_BROKEN_PIPE}"
        if r["rc"] not in (0, EXIT_BROKEN_PIPE):
            return f"exit status {r['rc']}"
        if problem_lines(r["stderr"]):
            return "not quiet"
        return None

    assert check(results, ("help to a closed stdout", "output to a closed stdout"), test) >= 45


def test_output_to_a_full_disk_is_one_line(results):
    def test(r):
        lines = problem_lines(r["stderr"])
        if r["rc"] != 1:
            return f"exit status {r['rc']}, expected 1"
        if len(lines) != 1 or "No space left on device (the disk is full" not in lines[0]:
            return "not one line saying the disk is full"
        return None

    assert check(results, ("output to a full disk",), test) >= 5


# ---------------------------------------------------------------- the handler, the parser
def test_the_handler_of_every_entry_point(monkeypatch, capsys):
    import errno

    from episervo.program.exits import EXIT_INTERNAL, EXIT_INTERRUPTED, guarded
    from episervo.errors import ConfigError

    def raises(exc):
        def work():
            raise exc

        return work

    monkeypatch.delenv("EPISERVO_DEBUG", raising=False)
    assert guarded("p", lambda: 3) == 3
    assert guarded("p", raises(ConfigError("bad value", "f.toml", "k"))) == 2
    assert guarded("p", raises(FileNotFoundError(errno.ENOENT, "No such file", "x/y"))) == 1
    assert guarded("p", raises(OSError(errno.ENOSPC, "No space left on device", "o"))) == 1
    assert guarded("p", lambda: b"\xff".decode()) == 2
    assert guarded("p", raises(KeyboardInterrupt())) == EXIT_INTERRUPTED
    assert guarded("p", lambda: {}["nope"]) == EXIT_INTERNAL
    err = capsys.readouterr().err.splitlines()
    assert err == [
        "p: error: f.toml:k: bad value",
        "p: error: x/y: No such file",
        "p: error: o: No space left on device (the disk is full: free some space, or write "
        "elsewhere)",
        "p: error: the input is not UTF-8 text (a binary file?): invalid start byte at byte 0",
        "",
        "p: interrupted",
        "p: error: internal error: KeyError: 'nope' (run with EPISERVO_DEBUG=1 for the traceback)",
    ], err
    monkeypatch.setenv("EPISERVO_DEBUG", "1")  # the traceback, for a bug
    with pytest.raises(KeyError):
        guarded("p", lambda: {}["nope"])


def test_a_bare_value_error_is_a_bug_and_only_a_check_is_a_usage_error(monkeypatch, capsys):
    """Exit 2 is for an EpiservoError that says the input or configuration is bad (what the
    checks raise) and for an ill-formed input file; a bare ValueError is a bug's: exit 70
    and the EPISERVO_DEBUG hint. A node's make(): a check's error exits 2 (the launcher
    aborts), an OSError 1 (the launcher may restart it: a device not there yet), a bug 70."""
    import errno
    import json as json_mod

    from episervo.program.exits import EXIT_INTERNAL, guarded
    from episervo.errors import ConfigError, InputError
    from episervo.runtime import entry as entry_mod

    def raises(exc):
        def work(*_):
            raise exc

        return work

    monkeypatch.delenv("EPISERVO_DEBUG", raising=False)
    assert guarded("p", raises(ValueError("math domain error"))) == EXIT_INTERNAL
    assert guarded("p", raises(InputError("KEY", "a key", "an empty one"))) == EXIT_USAGE
    assert guarded("p", lambda: json_mod.loads("{")) == EXIT_USAGE  # an ill-formed input file
    assert capsys.readouterr().err.splitlines() == [
        "p: error: internal error: ValueError: math domain error (run with EPISERVO_DEBUG=1 "
        "for the traceback)",
        "p: error: KEY: expected a key, got an empty one",
        "p: error: Expecting property name enclosed in double quotes: line 1 column 2 (char 1)",
    ]

    monkeypatch.setattr(entry_mod, "install_signal_handlers", lambda *a: None)
    parser = entry_mod.node_parser("episervo-x", "a node")
    nowhere = ["--connect", "tcp/127.0.0.1:1"]  # no launch to look for; nothing connects
    made = [
        (ConfigError("--rate must be > 0, got 0"), 2, "episervo-x: error: --rate must be > 0"),
        (ValueError("a bug"), EXIT_INTERNAL, "internal error: ValueError: a bug (run with"),
        (OSError(errno.ENODEV, "No such device", "/dev/video7"), 1, "/dev/video7: No such dev"),
    ]
    for exc, status, line in made:
        assert entry_mod.run_node(raises(exc), parser, nowhere) == status, exc
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and line in err, err

    # the checks of the node programs' own options: usage errors, exit 2 in one line
    from episervo_services import base, camera, tracker

    for entry, argv, said in [
        (tracker.entry, ["--match-threads", "-1"], "--match-threads must be >= 0"),
        (tracker.entry, ["--max-pairs", "-1"], "--max-pairs must be >= 0"),
        (tracker.entry, ["--cv-threads", "-1"], "--cv-threads must be >= 0"),
        (camera.entry, ["--clock", "lockstep", "--latency", "0.1"], "needs the realtime clock"),
        (base.entry, ["--delay-frames", "-1"], "delay_frames must be a whole number >= 0"),
        (base.entry, ["--rate", "0"], "base rate must be > 0 Hz"),
    ]:
        assert entry([*argv, *nowhere]) == EXIT_USAGE, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and said in err and "internal" not in err, err
    from episervo.cli.main import main

    assert main(["echo", " ", *nowhere]) == EXIT_USAGE
    assert "KEY: expected a key such as base/odom, got an empty one" in capsys.readouterr().err


def test_a_thread_that_fails_says_so_in_one_line(monkeypatch, capsys):
    from episervo.program.exits import guarded

    monkeypatch.delenv("EPISERVO_DEBUG", raising=False)
    saved = threading.excepthook
    monkeypatch.setattr(threading, "excepthook", saved)  # restored after the test

    def work() -> int:
        th = threading.Thread(target=lambda: 1 / 0, name="worker")
        th.start()
        th.join()
        return 0

    assert guarded("p", work) == 0
    assert capsys.readouterr().err.splitlines() == [
        "p (thread worker): error: internal error: ZeroDivisionError: division by zero (run "
        "with EPISERVO_DEBUG=1 for the traceback)"
    ]


@pytest.mark.parametrize(
    "argv, expect",
    [
        (
            ["lanch"],
            "episervo: error: argument COMMAND: invalid choice: 'lanch'; did you mean "
            "'launch'? (try 'episervo --help')",
        ),
        (
            ["launch", "x.toml", "--detatch"],
            "episervo launch: error: unrecognized arguments: "
            "--detatch (did you mean '--detach'?) (try 'episervo launch --help')",
        ),
        (["estop", "engag"], "did you mean 'engage'?"),
        (
            ["calib", "shw"],
            "episervo calib: error: argument ACTION: invalid choice: 'shw'; did "
            "you mean 'show'? (try 'episervo calib --help')",
        ),
        (
            ["launch"],
            "episervo launch: error: the following arguments are required: file (try "
            "'episervo launch --help')",
        ),
        (["info", "f.mcap", "--zzz"], "unrecognized arguments: --zzz (try 'episervo info --help')"),
    ],
)
def test_an_argument_error_is_one_line_with_a_close_match(capsys, argv, expect):
    from episervo.cli.main import main

    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == EXIT_USAGE and len(err.splitlines()) == 1 and expect in err, err


def test_the_cases_users_reported(tmp_path, capsys):
    """calib convert into a missing folder, calib show of a JSON list: one line each."""
    from episervo.cli.main import main

    cal = str(ROOT / "sim" / "scenarios" / "calibrations" / "omnidir-distorted.yaml")
    out = tmp_path / "missing" / "dir" / "x.toml"
    assert main(["calib", "convert", cal, "--size", "640x640", "-o", str(out)]) == 2
    listed = tmp_path / "l.json"
    listed.write_text("[1, 2]")
    assert main(["calib", "show", str(listed)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"episervo calib: error: {out}: cannot write: the folder {out.parent} does not exist "
        "(create it first)",
        f"episervo calib: error: {listed}: expected a table of calibration keys (schema, "
        "intrinsics, ...), got a list",
    ], err


# ---------------------------------------------------------------- launch files
LAUNCH = """
[launch]
{launch}
[[process]]
name = "router"
role = "router"
module = "episervo_services.router"
{process}
"""


@pytest.mark.parametrize(
    "launch, process, expect",
    [
        ('max_wall_s = "ten"', "", "[launch] max_wall_s: expected a number of seconds"),
        ("max_wall_s = -5", "", "got -5"),
        ("max_wall_s = 1e308", "", "got 1e+308"),
        ("max_wall_s = nan", "", "got nan"),
        ("max_start_failures = 0", "", "max_start_failures: expected a whole number >= 1"),
        ("start_window_s = true", "", "start_window_s: expected a number"),
        ("connect = 7447", "", 'connect: expected an endpoint string like "tcp/'),
        ("max_wal_s = 5", "", "unknown [launch] key(s) 'max_wal_s' (did you mean 'max_wall_s'?)"),
        ("", "restart_delay_s = -1", "restart_delay_s: expected a number of seconds in [0, 1e9]"),
        ("", "max_restarts = -1", "max_restarts: expected a whole number >= 0, got -1"),
        ("", "max_restarts = 1.5", "max_restarts: expected a whole number >= 0, got 1.5"),
        ("", 'args = "--listen"', "args: expected a list of strings"),
        ("", "args = [1, 2]", "args: expected a list of strings"),
        ("", 'args = ["{rn}"]', "with only {run}, {robot}, {connect} and {bridge}"),
        ("", 'restrat = "never"', "unknown key(s) 'restrat' (did you mean 'restart'?)"),
        ("", "connect_args = 1", "connect_args: expected true or false, got 1"),
        ("", 'restart = "allways"', "did you mean 'always'?"),
    ],
)
def test_launch_file_values_are_checked_in_one_line(tmp_path, launch, process, expect):
    from episervo.errors import ConfigError
    from episervo.launch import load_launch

    f = tmp_path / "l.toml"
    f.write_text(LAUNCH.format(launch=launch, process=process))
    with pytest.raises(ConfigError) as e:
        load_launch(f)
    msg = str(e.value)
    assert msg.startswith(f"{f}:") and expect in msg and "\n" not in msg, msg


@pytest.mark.parametrize("name", ["../../x", "a/b", ".", "..", ".hidden", "", "launch", 5])
def test_a_process_name_must_be_safe_as_a_file_name(tmp_path, name):
    from episervo.errors import ConfigError
    from episervo.launch import load_launch

    f = tmp_path / "l.toml"
    f.write_text(
        LAUNCH.format(launch="", process="").replace('name = "router"', f"name = {name!r}")
        if not isinstance(name, int)
        else LAUNCH.format(launch="", process="").replace('name = "router"', f"name = {name}")
    )
    with pytest.raises(ConfigError, match="name: expected a name safe as a file name"):
        load_launch(f)


def test_good_launch_files_still_load():
    from episervo.launch import load_launch

    for f in sorted((ROOT / "deploy").glob("*.toml")):
        assert load_launch(f).processes, f


# ---------------------------------------------------------------- Zenoh's errors
@pytest.mark.parametrize(
    "text, expect",
    [
        ("{bad", "not valid JSON5 at line 1, column 1: expected array"),
        ('{mode: "client", bogus_key: 1}', "unknown key 'bogus_key' at line 1"),
        (
            "{connect: {endpointz: []}}",
            "unknown key 'endpointz' at line 1, column 12; did you mean 'endpoints'?",
        ),
        (
            '{mode: "clent"}',
            "bad value 'clent' at line 1, column 8: expected one of router, "
            "peer, client; did you mean 'client'?",
        ),
    ],
)
def test_a_bad_zenoh_configuration_names_the_file_and_the_key(tmp_path, text, expect):
    from episervo.errors import ConfigError
    from episervo.runtime.zenoh_errors import read_config

    f = tmp_path / "c.json5"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        read_config(str(f))
    msg = str(e.value)
    assert msg.startswith(str(f)) and expect in msg and ".rs" not in msg, msg


def test_a_router_out_of_reach_is_explained(tmp_path):
    import zenoh

    from episervo.errors import ConfigError, RouterUnreachable
    from episervo.runtime.zenoh_errors import explain, unreachable

    raw = zenoh.ZError(
        "Unable to connect to any of [Single(tcp/127.0.0.1:1)]. Timeout! at "
        "/root/.cargo/git/checkouts/zenoh/src/net/runtime/orchestrator.rs:388."
    )
    e = explain(raw, ("tcp/127.0.0.1:1",))
    assert isinstance(e, RouterUnreachable) and e.exit_status == 1
    assert str(e) == (
        "cannot reach a Zenoh router at tcp/127.0.0.1:1 (no launch running? start one with "
        "'episervo launch FILE --detach', or give --connect/--config)"
    )
    tls = str(unreachable(("tls/127.0.0.1:1",), None))
    assert "--config DIR/clients/operator.json5" in tls, tls
    conf = tmp_path / "c.json5"
    conf.write_text(
        json.dumps(
            {
                "mode": "client",
                "connect": {"endpoints": ["tls/127.0.0.1:1"]},
                "transport": {"link": {"tls": {"root_ca_certificate": str(tmp_path / "ca.pem")}}},
            }
        )
    )
    gone = str(unreachable((), str(conf)))  # the endpoint from the file, the missing CA named
    assert "tls/127.0.0.1:1" in gone and f"{tmp_path / 'ca.pem'} (root_ca_certificate)" in gone
    bad = explain(
        zenoh.ZError(
            'Json5Err(Message { msg: "Endpoints must be of the form <protocol>/<address>'
            '[?<metadata>][#<config>]: foo at /x/endpoint.rs:615.", location: None })'
        )
    )
    assert isinstance(bad, ConfigError) and str(bad).startswith("bad endpoint 'foo'")


# ---------------------------------------------------------------- live keys
def test_echo_of_a_misspelt_key_gives_up_and_names_the_live_key():
    """`echo base/odomm` gives up after --timeout and says which live key is close; `echo`
    into a closed pipe ends quietly."""

    ep = free_endpoint()
    cmd = [sys.executable, "-m", "episervo.cli"]
    env = dict(os.environ, EPISERVO_DEBUG="")
    with router(ep):
        from conftest import client

        with client(ep, robot="sim", name="test-odom") as node:
            pub = node.publisher(node.keys.odom)
            stop = threading.Event()

            def publish() -> None:
                i = 0
                while not stop.is_set():
                    pub.put(odometry(float(i), i))
                    i += 1
                    stop.wait(0.02)

            th = threading.Thread(target=publish, daemon=True)
            th.start()
            try:
                r = subprocess.run(
                    [*cmd, "echo", "base/odomm", "--timeout", "1", "--connect", ep],
                    capture_output=True,
                    text=True,
                    timeout=60,
                    env=env,
                )
                rd, wr = os.pipe()
                os.close(rd)
                closed = subprocess.run(
                    [*cmd, "echo", "base/odom", "--count", "50", "--connect", ep],
                    stdout=wr,
                    stderr=subprocess.PIPE,
                    text=True,
                    timeout=60,
                    env=env,
                )
                os.close(wr)
            finally:
                stop.set()
                th.join(5)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines() == [
        "episervo echo: no message on episervo/sim/base/odomm within 1 s; did you mean base/odom?"
    ], r.stderr
    assert closed.returncode == EXIT_BROKEN_PIPE and closed.stderr == "", closed.stderr
