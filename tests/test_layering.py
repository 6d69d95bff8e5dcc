"""The core library stays pure: no networking, OpenCV, plotting or file I/O imports.

``episervo.tracking`` (OpenCV) and ``episervo.plots``/``episervo.cli`` are the library's
application layer and are not checked here."""

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

# the camera models are core; their file readers (camera/files.py: OpenCV, YAML) are not
CORE = [
    "camera/hyperbolic.py",
    "camera/unified.py",
    "camera/mask.py",
    "camera/model.py",
    "frames.py",
    "epipolar.py",
    "biconic.py",
    "checks.py",
    "errors.py",
    "params.py",
    "control",
]
FORBIDDEN = {
    "zenoh",
    "cv2",
    "matplotlib",
    "mcap",
    "msgpack",
    "episervo_sim",
    "socket",
    "os",
    "subprocess",
}
ROOT = Path(__file__).resolve().parents[1] / "episervo"


def core_files():
    for name in CORE:
        p = ROOT / name
        yield from (sorted(p.rglob("*.py")) if p.is_dir() else [p])


def test_core_imports_nothing_forbidden():
    bad = []
    for f in core_files():
        for node in ast.walk(ast.parse(f.read_text())):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods = [node.module]
            bad += [f"{f.name}: {m}" for m in mods if m.split(".")[0] in FORBIDDEN]
    assert not bad, bad


def test_controller_does_no_file_io():
    src = "".join(f.read_text() for f in (ROOT / "control").rglob("*.py"))
    assert "open(" not in src and "read_text" not in src


PROJECT = ROOT.parent


def _py_files(*dirs):
    for d in dirs:
        yield from sorted((PROJECT / d).rglob("*.py"))


def test_only_the_runtime_opens_zenoh_sessions():
    """Every process is a runtime Node; benchmarks/ keeps a bare-Zenoh baseline on purpose
    (it measures what the runtime costs) and is not checked, nor is the simulated ROS 2
    robot's bridge form (sim/ros2_links.py): it stands for zenoh-bridge-ros2dds, a program
    that is not episervo's."""
    bad = []
    for f in _py_files("episervo", "services", "sim", "deploy", "tests"):
        if f.parent.name == "runtime" or f.relative_to(PROJECT).as_posix() == "sim/ros2_links.py":
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "open"
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "zenoh"
            ):
                bad.append(f"{f.relative_to(PROJECT)}:{node.lineno}")
    assert not bad, bad


def test_every_service_is_a_small_node_class():
    from episervo.runtime import Node

    import importlib

    for f in sorted((PROJECT / "services").glob("*.py")):
        if f.name in (
            "__init__.py",
            "tools.py",
            "replay.py",
            "live.py",
            "teleop.py",
            "route_teach.py",
        ):
            continue  # tools, replay, live, teleop and route_teach: functions over tool nodes
        tree = ast.parse(f.read_text())
        classes = [n for n in tree.body if isinstance(n, ast.ClassDef)]
        mod = importlib.import_module(f"episervo_services.{f.stem}")
        nodes = [c for c in classes if issubclass(getattr(mod, c.name), Node)]
        if f.stem in ("base", "camera", "ros2_camera"):
            # the simulated devices and the ROS 2 camera run through the driver SDK's nodes
            assert "episervo.drivers" in f.read_text() and not classes, f.name
            continue
        assert len(nodes) == 1, f"{f.name}: {[c.name for c in classes]}"
        length = nodes[0].end_lineno - nodes[0].lineno + 1
        assert length <= 100, f"{f.name}: {nodes[0].name} is {length} lines"


def test_architecture_doc_names_every_module():
    doc = (PROJECT / "docs" / "architecture.md").read_text()
    missing = []
    for d in ("episervo", "sim", "services"):
        for f in sorted((PROJECT / d).rglob("*.py")):
            if f.name in ("__init__.py", "__main__.py"):
                continue
            rel = f.relative_to(PROJECT).as_posix()
            # named by its path, or as `name.py` in a doc that names its package folder
            pkg = f.parent.relative_to(PROJECT).as_posix()
            in_pkg = f"`{f.name}`" in doc and (f"{pkg}/" in doc or f"{f.parent.name}/" in doc)
            if rel not in doc and not in_pkg:
                missing.append(rel)
    assert not missing, f"docs/architecture.md does not name {missing}"


def _lint_imports(root: Path) -> subprocess.CompletedProcess:
    """Run import-linter over the tree at ``root`` (episervo/, sim/ and services/ as the
    packages they install as), with the contracts of pyproject.toml."""
    lint = Path(sys.executable).with_name("lint-imports")
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run(
        [str(lint), "--no-cache", str(root / "pyproject.toml")],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _copy_tree(dst: Path) -> Path:
    shutil.copy(PROJECT / "pyproject.toml", dst / "pyproject.toml")
    ignore = shutil.ignore_patterns("__pycache__")
    for folder, package in (("episervo", "episervo"), ("sim", "episervo_sim")):
        shutil.copytree(PROJECT / folder, dst / package, ignore=ignore)
    shutil.copytree(PROJECT / "services", dst / "episervo_services", ignore=ignore)
    return dst


@pytest.mark.multiprocess
def test_the_import_contract_holds_and_catches_a_core_module_importing_the_runtime(tmp_path):
    """The layers of docs/architecture.md are a contract in pyproject.toml (``make lint`` runs
    it): the tree keeps it, and one relative import of the runtime from the core breaks it."""
    tree = _copy_tree(tmp_path)
    kept = _lint_imports(tree)
    assert kept.returncode == 0, kept.stdout[-3000:] + kept.stderr[-2000:]
    law = tree / "episervo" / "control" / "progress.py"
    law.write_text(law.read_text() + "\nfrom ..runtime import Node  # noqa\n")
    broken = _lint_imports(tree)
    assert broken.returncode != 0, broken.stdout[-2000:]
    assert "episervo.control is not allowed to import episervo.runtime" in broken.stdout, (
        broken.stdout[-3000:]
    )


def test_every_package_folder_is_installed():
    """pyproject.toml lists the packages (sim/ and services/ install under other names): a
    package folder missing from the list would be left out of a wheel."""
    import tomllib

    listed = set(
        tomllib.loads((PROJECT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    names = {"episervo": "episervo", "sim": "episervo_sim", "services": "episervo_services"}
    found = set()
    for folder, package in names.items():
        for init in (PROJECT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(PROJECT / folder).parts
            found.add(".".join((package, *rel)))
    assert found == listed, (sorted(found - listed), sorted(listed - found))


def test_the_architecture_doc_lists_the_contracts_layers():
    import re
    import tomllib

    py = tomllib.loads((PROJECT / "pyproject.toml").read_text())
    layers = py["tool"]["importlinter"]["contracts"][0]["layers"]
    doc = (PROJECT / "docs" / "architecture.md").read_text()
    m = re.search(r"<!-- layers:begin -->\n```\n(.*?)\n```\n<!-- layers:end -->", doc, re.S)
    assert m, "docs/architecture.md has no layers block"
    assert m.group(1).splitlines() == layers, "copy pyproject.toml's layers into the doc"
