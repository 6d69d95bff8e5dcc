"""sim/ and services/ install as episervo_sim and episervo_services: the old spellings are
refused with the new name, a user's own package of the old name still runs, and nothing the
project ships spells the old names."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from episervo.errors import ConfigError
from episervo.launch.spec import load_launch

ROOT = Path(__file__).resolve().parents[1]
OLD = re.compile(r"(-m |module = \"|module=\")(sim|services)\.[a-z_]+")


def launch_with(tmp_path: Path, module: str) -> Path:
    p = tmp_path / "x.toml"
    p.write_text(
        '[launch]\nrobot = "r"\nconnect = "tcp/127.0.0.1:1"\n'
        f'[[process]]\nname = "a"\nrole = "other"\nmodule = "{module}"\n'
    )
    return p


def test_a_launch_file_with_the_old_spelling_is_refused_with_the_new_name(tmp_path):
    for old, new in (
        ("services.tracker", "episervo_services.tracker"),
        ("sim.judge", "episervo_sim.judge"),
    ):
        with pytest.raises(ConfigError) as e:
            load_launch(launch_with(tmp_path, old))
        assert f"module {old!r} is {new!r} now" in str(e.value), e.value


def test_a_users_own_sim_package_runs(tmp_path, monkeypatch):
    pkg = tmp_path / "own" / "sim"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "mydriver.py").write_text("print('mine')\n")
    monkeypatch.syspath_prepend(str(tmp_path / "own"))
    for name in [m for m in sys.modules if m == "sim" or m.startswith("sim.")]:
        monkeypatch.delitem(sys.modules, name)
    spec = load_launch(launch_with(tmp_path, "sim.mydriver"))
    assert spec.processes[0].module == "sim.mydriver"
    with pytest.raises(ConfigError, match="No module named 'sim.nothing'"):
        load_launch(launch_with(tmp_path, "sim.nothing"))
    for name in [m for m in sys.modules if m == "sim" or m.startswith("sim.")]:
        monkeypatch.delitem(sys.modules, name)


@pytest.mark.multiprocess
def test_python_dash_m_with_the_old_name_says_the_new_one_and_the_new_one_runs(tmp_path):
    old = subprocess.run(
        [sys.executable, "-m", "services.tracker", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert old.returncode == 1, old
    lines = old.stderr.strip().splitlines()
    assert len(lines) == 1 and "episervo_services" in lines[0], old.stderr
    new = subprocess.run(
        [sys.executable, "-m", "episervo_services.tracker", "--help"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert new.returncode == 0 and new.stdout.startswith("usage: episervo-tracker"), new


def test_nothing_the_project_ships_spells_the_old_names():
    files = [ROOT / "README.md", ROOT / "Makefile", ROOT / ".ci" / "run"]
    for d in ("deploy", "docs", "benchmarks", "episervo", "sim", "services"):
        files += [
            p
            for p in (ROOT / d).rglob("*")
            if p.is_file()
            and p.suffix in (".md", ".toml", ".service", ".sh", ".json5", ".py", ".yaml", "")
        ]
    bad = [
        f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
        for p in files
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1)
        if OLD.search(line)
        and "RENAMED" not in line
        and "not sim.X" not in line
        and "not services.X" not in line
    ]
    assert not bad, bad
