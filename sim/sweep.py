"""Many runs from random starts: convergence rate and error distribution."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from episervo.control import Phase

from .executors import map_runs
from .runner import run_scenario
from .scenario import Scenario


@dataclass(frozen=True, kw_only=True)
class SweepSpec:
    """starts: number of random starts. half_extent: starts uniform in a square of this half
    side around the goal, metres; headings uniform in (-pi, pi]. seed: start layout seed.
    noise_levels / calib_errors: every start runs at each (noise_px, calib_error_pct) pair.
    tol_position_m / tol_heading_deg: a run whose ground-truth error is within both counts as
    a success ("ok"), whatever the controller's verdict."""

    starts: int = 200
    half_extent: float = 10.0
    seed: int = 1
    noise_levels: tuple[float, ...] = (0.0,)
    calib_errors: tuple[float, ...] = (0.0,)
    tol_position_m: float = 0.01
    tol_heading_deg: float = 0.1


def random_starts(spec: SweepSpec, goal, scenario: Scenario | None = None) -> np.ndarray:
    """(starts, 3) start poses (x, y, theta) around ``goal``. With rendered features the
    hall's pillars are real obstacles: starts whose straight path to the goal passes within
    1 m of a pillar are drawn again (the controller has no obstacle avoidance)."""
    rng = np.random.default_rng(spec.seed)
    if scenario is not None and scenario.run.features == "rendered" and scenario.world.pillars:
        from .render.hall import SceneAtlas
        from .track_eval import random_clear_starts
        from .world import hall_scene

        geo = SceneAtlas(
            scene=hall_scene(scenario.world),
            atlas_bgr=None,
            atlas_gray=None,
            vertical_offsets=None,
            floor_offset=(0, 0),
            ceiling_offset=(0, 0),
            pillar_xyr=np.array(scenario.world.pillars, dtype=float).reshape(-1, 3),
        )
        return random_clear_starts(geo, goal, spec.starts, spec.half_extent, rng)
    xy = rng.uniform(-spec.half_extent, spec.half_extent, (spec.starts, 2))
    th = np.pi - rng.uniform(0.0, 2 * np.pi, spec.starts)  # (-pi, pi]
    out = np.column_stack([xy[:, 0] + goal[0], xy[:, 1] + goal[1], th])
    if scenario is not None:  # keep 1.5 m inside the walls (redraw, bounded)
        w = scenario.world
        for _ in range(1000):
            bad = (np.abs(out[:, 0]) > w.half_x - 1.5) | (np.abs(out[:, 1]) > w.half_y - 1.5)
            if not bad.any():
                break
            out[bad, :2] = rng.uniform(
                -spec.half_extent, spec.half_extent, (int(bad.sum()), 2)
            ) + np.array(goal[:2])
    return out


def _one(args) -> dict:
    scenario, start, noise, calib, seed = args
    sc = replace(scenario, start=tuple(map(float, start)))
    sc = sc.with_run(noise_px=noise, calib_error_pct=calib, seed=seed)
    m = run_scenario(sc).metrics
    m.pop("phase_changes", None)
    return m


def run_sweep(
    scenario: Scenario,
    spec: SweepSpec,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    cluster: str | None = None,
) -> dict:
    """Run every (start, noise, calibration error) and summarise per condition. The runs run
    on ``workers`` local processes, or on the Dask cluster at ``cluster`` (sim/executors.py):
    the same results either way."""
    starts = random_starts(spec, scenario.goal, scenario)
    jobs = [
        (scenario, s, nz, ce, spec.seed * 100003 + i)
        for nz in spec.noise_levels
        for ce in spec.calib_errors
        for i, s in enumerate(starts)
    ]
    results = map_runs(_one, jobs, workers=workers, cluster=cluster, progress=progress, chunksize=2)
    conditions = []
    for nz in spec.noise_levels:
        for ce in spec.calib_errors:
            rs = [r for r in results if r["noise_px"] == nz and r["calib_error_pct"] == ce]
            conditions.append(summarise_condition(rs, nz, ce, spec))
    return {
        "scenario": scenario.name,
        "controller": scenario.run.controller,
        "spec": spec.__dict__,
        "conditions": conditions,
        "runs": results,
    }


def _pct(a, q):
    return float(np.percentile(a, q)) if len(a) else math.nan


def summarise_condition(rs: list[dict], noise: float, calib: float, spec: SweepSpec) -> dict:
    """One condition's table row: verdicts (DONE / STALLED / FAILED / TIMEOUT), ground truth
    (converged: within each run's own tolerance; ok: within the sweep's), false_done (DONE but
    not converged), and error percentiles over all runs (not only the converged ones)."""
    pos = np.array([r["position_error_m"] for r in rs])
    head = np.abs(np.array([r["heading_error_deg"] for r in rs]))
    rel = np.array([r["position_error_m"] / max(r["start_distance_m"], 1e-9) for r in rs])
    ok = [
        r
        for r in rs
        if r["position_error_m"] <= spec.tol_position_m
        and abs(r["heading_error_deg"]) <= spec.tol_heading_deg
    ]
    verdicts: dict[str, int] = {}
    for r in rs:
        verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
    n = max(len(rs), 1)
    return {
        "noise_px": noise,
        "calib_error_pct": calib,
        "runs": len(rs),
        "verdicts": verdicts,
        "done": verdicts.get(Phase.DONE.value, 0),
        "done_rate": verdicts.get(Phase.DONE.value, 0) / n,
        "converged": sum(r["converged"] for r in rs),
        "converged_rate": sum(r["converged"] for r in rs) / n,
        "false_done": sum(r["false_done"] for r in rs),
        "within_tolerance": len(ok),
        "success_rate": len(ok) / n,
        "tolerance": {"position_m": spec.tol_position_m, "heading_deg": spec.tol_heading_deg},
        "position_error_m": {
            "median": _pct(pos, 50),
            "p95": _pct(pos, 95),
            "max": float(pos.max()) if len(pos) else math.nan,
        },
        "relative_position_error": {"median": _pct(rel, 50), "p95": _pct(rel, 95)},
        "heading_error_deg": {
            "median": _pct(head, 50),
            "p95": _pct(head, 95),
            "max": float(head.max()) if len(head) else math.nan,
        },
        "sim_time_s": {"median": _pct([r["sim_time_s"] for r in rs], 50)},
        "failures": [
            {
                "start": r["start_pose"],
                "verdict": r["verdict"],
                "reason": r["reason"],
                "position_error_m": r["position_error_m"],
                "heading_error_deg": r["heading_error_deg"],
            }
            for r in rs
            if r not in ok
        ][:50],
        **({"selfcal": _selfcal_stats(rs)} if any("selfcal" in r for r in rs) else {}),
    }


def _selfcal_stats(rs: list[dict]) -> dict:
    """The online calibration over a condition's runs: for the calibration given and the
    one each run ended with, the worst and median image-centre error (px) and azimuth RMS
    error (deg) against the truth, and how many runs refined their camera."""
    out: dict = {"runs_refined": sum(r["selfcal"]["applied"] > 0 for r in rs if "selfcal" in r)}
    for which in ("given", "refined"):
        t = [r["selfcal"]["truth"][which] for r in rs if "selfcal" in r]
        for key in ("centre_error_px", "azimuth_rms_deg"):
            v = np.array([x[key] for x in t if x[key] is not None], dtype=float)
            out[f"{which}_{key}"] = {"median": _pct(v, 50), "max": _pct(v, 100)}
    return out


def format_table(summary: dict) -> str:
    """A plain-text table of a sweep summary."""
    head = (
        f"{'noise px':>8} {'calib %':>7} {'runs':>5} {'done %':>6} {'conv %':>6} "
        f"{'ok %':>6} {'falseDONE':>9} {'pos med m':>10} {'pos p95 m':>10} "
        f"{'hdg med':>8} {'hdg p95':>8}"
    )
    c0 = summary["conditions"][0] if summary["conditions"] else None
    tol = (
        f"ok = within {c0['tolerance']['position_m'] * 100:g} cm and "
        f"{c0['tolerance']['heading_deg']:g} deg (ground truth); conv = within the run's "
        f"tolerance; done = the controller said DONE"
        if c0
        else ""
    )
    lines = [
        f"scenario {summary['scenario']}, controller {summary['controller']}; {tol}",
        head,
        "-" * len(head),
    ]
    for c in summary["conditions"]:
        lines.append(
            f"{c['noise_px']:8.2f} {c['calib_error_pct']:7.2f} {c['runs']:5d} "
            f"{100 * c['done_rate']:6.1f} {100 * c['converged_rate']:6.1f} "
            f"{100 * c['success_rate']:6.1f} {c['false_done']:9d} "
            f"{c['position_error_m']['median']:10.4f} "
            f"{c['position_error_m']['p95']:10.4f} "
            f"{c['heading_error_deg']['median']:8.4f} "
            f"{c['heading_error_deg']['p95']:8.4f}"
        )
        others = {k: v for k, v in c["verdicts"].items() if k != Phase.DONE.value}
        if others:
            lines.append(
                " " * 9 + "other verdicts: " + ", ".join(f"{k} {v}" for k, v in others.items())
            )
        if "selfcal" in c:
            sc = c["selfcal"]
            lines.append(
                " " * 9 + f"selfcal: {sc['runs_refined']} runs refined; image centre error "
                f"{sc['given_centre_error_px']['max']:.2f} -> "
                f"{sc['refined_centre_error_px']['max']:.2f} px, azimuth RMS "
                f"{sc['given_azimuth_rms_deg']['max']:.3f} -> "
                f"{sc['refined_azimuth_rms_deg']['max']:.3f} deg (worst run, given -> refined)"
            )
    return "\n".join(lines)
