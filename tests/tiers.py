"""The test tiers, held apart (a pytest plugin, loaded by conftest.py).

``make test-fast`` runs the tests not marked ``multiprocess`` (nor ``slow``): what runs in
this process alone. Any test that starts a child process (subprocess, fork, posix_spawn,
multiprocessing) or opens a Zenoh session without the mark fails at its teardown, naming the
mark -- whether the test itself, one of its fixtures or a session fixture it was the first to
ask for did it -- so the tiers cannot drift apart.

A failing multi-process test shows the tail of every log its children wrote: the ``*.log``
files under its tmp_path (launch run folders, node logs), newest first."""

from __future__ import annotations

import multiprocessing.process
import os
import re
import subprocess
from pathlib import Path

import pytest

#: how many lines of each child's log a failing multi-process test shows, and of how many logs
LOG_TAIL_LINES = 15
LOG_TAIL_FILES = 30

MARK = "multiprocess"
_spawns: list[str] | None = None  # what the running unmarked test started; None otherwise


def _record(what: str | None) -> None:
    if _spawns is not None and what is not None:
        _spawns.append(what)


def _wrap(owner, name: str, what) -> None:
    real = getattr(owner, name)

    def wrapper(*a, **kw):
        _record(what(*a) if callable(what) else what)
        return real(*a, **kw)

    wrapper.__wrapped__ = real  # type: ignore[attr-defined]
    setattr(owner, name, wrapper)


#: children a library starts for itself, not the test: matplotlib's font manager runs
#: ``fc-list`` once to build its font cache on a machine that has none (a fresh CI machine),
#: in whichever test first imports it
LIBRARY_HELPERS = frozenset({"fc-list"})


def _popen_what(self, args=None, *rest) -> str | None:
    shown = args if isinstance(args, str) else list(args or [])[:3]
    first = shown.split()[0] if isinstance(shown, str) and shown else (shown or [""])[0]
    if os.path.basename(str(first)) in LIBRARY_HELPERS:
        return None
    return f"a child process ({shown})"


def pytest_configure(config) -> None:
    _wrap(subprocess.Popen, "__init__", _popen_what)
    for name in ("fork", "forkpty", "posix_spawn", "posix_spawnp"):
        if hasattr(os, name):
            _wrap(os, name, f"a child process (os.{name})")
    _wrap(multiprocessing.process.BaseProcess, "start", "a multiprocessing process")
    import zenoh

    _wrap(zenoh, "open", "a Zenoh session")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Count what the test starts from the setup of its first fixture to its last teardown."""
    global _spawns
    _spawns = None if item.get_closest_marker(MARK) is not None else []
    item.stash[_KEY] = _spawns
    try:
        return (yield)
    finally:
        _spawns = None


_KEY = pytest.StashKey[list]()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    seen = item.stash.get(_KEY, None)
    if call.when == "teardown" and seen and report.passed:
        report.outcome = "failed"
        report.longrepr = (
            f"{item.nodeid} starts {seen[0]} but is not marked {MARK}: add "
            f"@pytest.mark.{MARK} (or pytestmark) so make test-fast leaves it to make test"
        )
    if report.failed and item.get_closest_marker(MARK) is not None:
        for name, text in child_log_tails(_roots(item)):
            report.sections.append((f"child log {name}", text))
    return report


def _roots(item) -> list[Path]:
    """The test's tmp_path, or the folders pytest made for it under the base temp."""
    tmp = getattr(item, "funcargs", {}).get("tmp_path")
    if tmp is not None:
        return [Path(tmp)]
    try:
        base = item.config._tmp_path_factory.getbasetemp()
    except (AttributeError, OSError):
        return []
    prefix = re.sub(r"[\W]", "_", item.name)[:30]
    return [p for p in base.glob(f"{prefix}*") if p.is_dir()]


def child_log_tails(roots: list[Path]) -> list[tuple[str, str]]:
    """(log path, its last LOG_TAIL_LINES lines) of the newest *.log files under ``roots``."""
    logs = [p for root in roots if root.is_dir() for p in root.rglob("*.log")]
    logs.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    out = []
    for p in logs[:LOG_TAIL_FILES]:
        try:
            lines = p.read_text(errors="replace").splitlines()[-LOG_TAIL_LINES:]
        except OSError as e:
            lines = [f"(unreadable: {e})"]
        out.append((str(p), "\n".join(lines) or "(empty)"))
    return out
