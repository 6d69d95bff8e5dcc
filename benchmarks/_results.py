"""Where every benchmark writes its figures: ``<out>/<file>``, a JSON document with the
benchmark's name and the machine it ran on, then the benchmark's own fields."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path


def write_results(out_dir: str | Path, file: str, name: str, doc: dict) -> Path:
    """Write ``doc`` (the benchmark's fields; ``results`` by convention) as ``out_dir/file``,
    with ``benchmark: name`` and the machine first; returns the path (and says it)."""
    full = {
        "benchmark": name,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        **doc,
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / file
    path.write_text(json.dumps(full, indent=2, default=float) + "\n")
    print(f"wrote {path}")
    return path
