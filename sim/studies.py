"""Robustness studies of the in-process loop: the frame-rate x delay x drop matrix.

Each cell runs the scenario (one start, or several) under one set of timing conditions and
reports the controller's verdict next to the ground truth. Cells are independent processes'
work, so they run in a pool or on a Dask cluster (sim/executors.py); the table and the JSON
hold every figure.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from .executors import map_runs
from .runner import run_scenario
from .scenario import Scenario
from .sweep import SweepSpec, random_starts


@dataclass(frozen=True, kw_only=True)
class MatrixSpec:
    """rates_hz, delays (frames), drops (fractions): the axes. dt_jitter: +/- fraction of
    every frame interval in every cell. starts: runs per cell (the scenario's start first,
    then random ones). tol_position_m, tol_heading_deg: a cell passes when every run in it
    is within both (ground truth) and none says DONE outside them."""

    rates_hz: tuple[float, ...] = (5.0, 10.0, 30.0, 60.0)
    delays: tuple[int, ...] = (0, 2, 5)
    drops: tuple[float, ...] = (0.0, 0.2)
    dt_jitter: float = 0.5
    starts: int = 1
    tol_position_m: float = 0.01
    tol_heading_deg: float = 0.1
    seed: int = 1


def _cell(args) -> dict:
    sc, start, hz, delay, drop, jitter, seed = args
    s = replace(sc, start=tuple(float(v) for v in start))
    s = s.with_run(
        rate_hz=hz,
        delay_frames=delay,
        drop=drop,
        dt_jitter=jitter,
        seed=seed,
        max_time_s=max(sc.run.max_time_s, 600.0),
    )
    m = run_scenario(s).metrics
    return {
        k: m[k]
        for k in (
            "verdict",
            "converged",
            "false_done",
            "reason",
            "position_error_m",
            "heading_error_deg",
            "sim_time_s",
            "steps",
            "start_pose",
            "distance_estimate_m",
        )
    }


def condition_matrix(
    scenario: Scenario,
    spec: MatrixSpec,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    cluster: str | None = None,
) -> dict:
    """Run every (rate, delay, drop) cell; returns {"cells": [...], "passed": bool, ...}.
    The runs run on ``workers`` local processes, or on the Dask cluster at ``cluster``."""
    starts = [tuple(scenario.start)]
    if spec.starts > 1:
        extra = random_starts(
            SweepSpec(starts=spec.starts - 1, seed=spec.seed), scenario.goal, scenario
        )
        starts += [tuple(r) for r in extra]
    axes = list(itertools.product(spec.rates_hz, spec.delays, spec.drops))
    jobs = [
        (scenario, st, hz, d, dr, spec.dt_jitter, spec.seed * 1009 + i)
        for (hz, d, dr) in axes
        for i, st in enumerate(starts)
    ]
    runs = map_runs(_cell, jobs, workers=workers, cluster=cluster, progress=progress)
    cells = []
    for i, (hz, d, dr) in enumerate(axes):
        rs = runs[i * len(starts) : (i + 1) * len(starts)]
        pos = np.array([r["position_error_m"] for r in rs])
        head = np.abs([r["heading_error_deg"] for r in rs])
        ok = bool(
            np.all(pos <= spec.tol_position_m)
            and np.all(head <= spec.tol_heading_deg)
            and not any(r["false_done"] for r in rs)
        )
        verdicts: dict[str, int] = {}
        for r in rs:
            verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
        cells.append(
            {
                "rate_hz": hz,
                "delay_frames": d,
                "drop": dr,
                "passed": ok,
                "verdicts": verdicts,
                "false_done": sum(r["false_done"] for r in rs),
                "position_error_m_max": float(pos.max()),
                "heading_error_deg_max": float(head.max()),
                "sim_time_s_median": float(np.median([r["sim_time_s"] for r in rs])),
                "runs": rs,
            }
        )
    return {
        "scenario": scenario.name,
        "features": scenario.run.features,
        "controller": scenario.run.controller,
        "spec": spec.__dict__,
        "passed": all(c["passed"] for c in cells),
        "cells": cells,
    }


def format_matrix(result: dict) -> str:
    sp = result["spec"]
    lines = [
        f"scenario {result['scenario']}, {result['features']} features, controller "
        f"{result['controller']}; dt jitter +/-{sp['dt_jitter'] * 100:g} %, "
        f"{sp['starts']} start(s) per cell; pass = every run within "
        f"{sp['tol_position_m'] * 100:g} cm and {sp['tol_heading_deg']:g} deg, no false DONE",
        f"{'rate Hz':>7} {'delay':>5} {'drop':>5} {'pass':>5} {'pos max cm':>10} "
        f"{'hdg max deg':>11} {'t med s':>7}  verdicts",
    ]
    for c in result["cells"]:
        v = ", ".join(f"{k} {n}" for k, n in sorted(c["verdicts"].items()))
        lines.append(
            f"{c['rate_hz']:7g} {c['delay_frames']:5d} {c['drop']:5.2f} "
            f"{'yes' if c['passed'] else 'NO':>5} {c['position_error_m_max'] * 100:10.3f} "
            f"{c['heading_error_deg_max']:11.4f} {c['sim_time_s_median']:7.1f}  {v}"
        )
    n_ok = sum(c["passed"] for c in result["cells"])
    lines.append(f"{n_ok}/{len(result['cells'])} cells pass")
    return "\n".join(lines)
