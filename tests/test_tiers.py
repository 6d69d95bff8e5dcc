"""The tier guard of tests/tiers.py, run on small test files of its own (pytester): an
unmarked test that starts a process or a Zenoh session fails naming the mark, through a
fixture too; a marked one passes, and so does an unmarked one in which a library starts its
own helper (matplotlib's fc-list); and a failing marked test shows its children's logs."""

from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

FILES = {
    "test_inner": """
import subprocess, sys
import pytest

@pytest.fixture(scope="session")
def started():
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return True

def test_pure():
    assert 1 + 1 == 2

def test_a_library_building_its_font_cache():  # matplotlib's first import on a new machine
    try:
        subprocess.run(["fc-list", "--help"], capture_output=True)
    except OSError:
        pass
    assert True

def test_spawns():
    subprocess.run([sys.executable, "-c", "pass"], check=True)

def test_through_a_session_fixture(started):
    assert started

@pytest.mark.multiprocess
def test_marked_spawns():
    subprocess.run([sys.executable, "-c", "pass"], check=True)

@pytest.mark.multiprocess
def test_marked_fails_with_a_log(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "tracker.log").write_text("line 1\\nthe tracker's last words\\n")
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    assert False, "on purpose"
""",
}


@pytest.mark.multiprocess
def test_the_guard_fails_unmarked_spawners_and_failures_show_child_logs(pytester, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).parent))  # tests/tiers.py
    pytester.makepyfile(**FILES)
    pytester.makeini("[pytest]\nmarkers =\n    multiprocess: x\n")
    result = pytester.runpytest_subprocess("-p", "tiers", "-q", "-rA")
    out = result.stdout.str()
    result.assert_outcomes(passed=5, failed=1, errors=2)  # 2 errors at teardown
    assert "test_pure PASSED" in out or "PASSED test_inner.py::test_pure" in out, out
    for name in ("test_spawns", "test_through_a_session_fixture"):
        assert f"test_inner.py::{name} starts a child process" in out, out
        assert "is not marked multiprocess" in out, out
    assert "ERROR test_inner.py::test_marked_spawns" not in out, out
    assert "ERROR test_inner.py::test_a_library_building" not in out, out
    assert "child log" in out and "the tracker's last words" in out, out


def test_the_longest_first_order_names_files_that_exist_and_runs_them_first(request):
    from schedule import LONGEST_FIRST

    here = Path(__file__).parent
    assert [n for n in LONGEST_FIRST if not (here / n).is_file()] == []
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
    # in this session's collection (whatever was selected), the named files come first
    names = [item.path.name for item in request.session.items]
    rank = [LONGEST_FIRST.index(n) if n in LONGEST_FIRST else len(LONGEST_FIRST) for n in names]
    assert rank == sorted(rank)
