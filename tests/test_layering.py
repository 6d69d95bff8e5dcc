"""The core library stays pure: no networking, OpenCV, plotting or file I/O imports.

``episervo.tracking`` (OpenCV) and ``episervo.plots``/``episervo.cli`` are the library's
application layer and are not checked here."""

import ast
from pathlib import Path

CORE = ["camera.py", "frames.py", "epipolar.py", "biconic.py", "checks.py", "errors.py",
        "control"]
FORBIDDEN = {"zenoh", "cv2", "matplotlib", "mcap", "msgpack", "sim", "socket", "os",
             "subprocess"}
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
