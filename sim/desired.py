"""Render a scenario's goal view as the desired image (a launch's setup step)::

python -m episervo_sim.desired --scenario paper --out runs/x/desired.png
"""

from __future__ import annotations

from pathlib import Path

import cv2

from episervo.program.exits import guarded
from episervo.program.parser import Parser

from .scenario import load_scenario
from .virtual_camera import VirtualCamera


def render_desired(scenario: str, out: Path) -> Path:
    sc = load_scenario(scenario)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), VirtualCamera(sc).desired_image(sc.goal)):
        raise OSError(f"cannot write {out}")
    return out


def entry(argv=None) -> int:
    p = Parser(prog="python -m episervo_sim.desired", description=__doc__)
    p.add_argument("--scenario", default="paper")
    p.add_argument("--out", required=True)

    def work() -> int:
        a = p.parse_args(argv)
        print(f"desired image of {a.scenario}: {render_desired(a.scenario, Path(a.out))}")
        return 0

    return guarded(p.prog, work)


if __name__ == "__main__":
    raise SystemExit(entry())
