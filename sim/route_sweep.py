"""``route sweep``: repeat a route from perturbed starts and tabulate what the done-when
criteria of issue 27 ask (within tolerance at the last key, lateral deviation, collisions,
false DONE, speed against the teach run).

Starts are drawn uniformly in a disc of ``radius`` metres about the route's first key, with
the heading within +/- ``heading_spread_deg`` of its heading; a start whose robot disc (the
run's ``robot_radius_m`` plus 5 cm) is not clear of every obstacle, or whose straight way to
the first key is not, is drawn again (the controller has no obstacle avoidance; bounded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from episervo.control import Phase
from episervo.errors import ConfigError

from .executors import map_runs
from .scenario import Scenario


@dataclass(frozen=True, kw_only=True)
class RouteSweepSpec:
    """repeats: how many. radius_m, heading_spread_deg: the start perturbation. along: the
    disc is about a point drawn uniformly along the taught path (not the first key), the
    heading any (a robot put down anywhere near the route: it joins at the best key). seed:
    of the starts. tol_position_m, tol_heading_deg: 'ok' at the last key within these."""

    repeats: int = 20
    radius_m: float = 0.5
    heading_spread_deg: float = 20.0
    along: bool = False
    seed: int = 1
    tol_position_m: float = 0.01
    tol_heading_deg: float = 0.1


def route_starts(scenario: Scenario, first, spec: RouteSweepSpec, taught=None) -> np.ndarray:
    """(repeats, 3) start poses about the first key's pose ``first`` (x m, y m, theta rad),
    or with ``spec.along`` about points of ``taught`` ((T, >=2) the taught path, metres)."""
    from .world import floor_plan
    from .floorplan import clearance

    rng = np.random.default_rng(spec.seed)
    plan = floor_plan(scenario.world)
    need = scenario.run.robot_radius_m + 0.05
    out = []
    for _ in range(200 * spec.repeats):
        if len(out) == spec.repeats:
            break
        r = spec.radius_m * math.sqrt(rng.uniform())
        a = rng.uniform(-math.pi, math.pi)
        if spec.along:
            at = taught[int(rng.integers(len(taught)))]
            x, y = at[0] + r * math.cos(a), at[1] + r * math.sin(a)
            th = rng.uniform(-math.pi, math.pi)
            way = np.linspace([x, y], at[:2], 12)  # in sight of the route
        else:
            x, y = first[0] + r * math.cos(a), first[1] + r * math.sin(a)
            spread = math.radians(rng.uniform(-spec.heading_spread_deg, spec.heading_spread_deg))
            th = first[2] + spread
            way = np.linspace([x, y], first[:2], 12)
        if clearance(plan, way)[0].min() >= need:
            out.append((x, y, math.atan2(math.sin(th), math.cos(th))))
    if len(out) < spec.repeats:
        raise ConfigError(
            f"only {len(out)} of {spec.repeats} starts within {spec.radius_m} m of the route's "
            "start are clear of the obstacles: give a smaller --start-radius",
            key="start_radius",
        )
    return np.array(out)


def _one(job) -> dict:
    from episervo.route.folder import load_route

    from .route_repeat import repeat_route

    scenario, folder, start, i = job
    res = repeat_route(scenario, load_route(folder), start=start)
    m = res.metrics
    m.pop("phase_changes", None)
    m["repeat"] = i
    m["path_xy"] = res.path[:: max(1, len(res.path) // 2000), :2].tolist()  # for the figure
    return m


def run_route_sweep(
    scenario: Scenario,
    folder: str | Path,
    spec: RouteSweepSpec,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    cluster: str | None = None,
) -> dict:
    """Repeat the route of ``folder`` from ``spec.repeats`` starts; the table's figures. The
    repeats run on ``workers`` local processes, or on the Dask cluster at ``cluster`` (whose
    workers read ``folder`` at the same path)."""
    from episervo.route.folder import load_route

    route = load_route(folder)
    first = route.keys[0].pose_truth or route.keys[0].pose_odom
    truth = None
    if spec.along:
        from episervo.route.folder import load_truth_path

        truth = load_truth_path(folder)
        if truth is None:
            raise ConfigError("--along-route needs the teach run's path (truth_path.csv)")
        truth = truth[:, 1:3]
    starts = route_starts(scenario, first, spec, truth)
    jobs = [(scenario, str(folder), tuple(map(float, s)), i) for i, s in enumerate(starts)]
    runs = map_runs(_one, jobs, workers=workers, cluster=cluster, progress=progress)
    return {
        "route": route.name,
        "scenario": scenario.name,
        "spec": spec.__dict__,
        "summary": summarise(runs, spec),
        "runs": runs,
    }


def summarise(runs: list[dict], spec: RouteSweepSpec) -> dict:
    """The done-when figures over the repeats."""
    ok = [
        r
        for r in runs
        if r["verdict"] == Phase.DONE.value
        and r["position_error_m"] <= spec.tol_position_m
        and abs(r["heading_error_deg"]) <= spec.tol_heading_deg
    ]
    lat_rms = [r["route"]["lateral_rms_m"] for r in runs if r["route"]["lateral_rms_m"] is not None]
    lat_max = [r["route"]["lateral_max_m"] for r in runs if r["route"]["lateral_max_m"] is not None]
    speed = [r["route"]["mean_speed_ratio"] for r in runs if r["route"]["mean_speed_ratio"]]
    verdicts: dict[str, int] = {}
    for r in runs:
        verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
    pos = sorted(r["position_error_m"] for r in ok)
    return {
        "repeats": len(runs),
        "within_tolerance": len(ok),
        "verdicts": verdicts,
        "false_done": sum(bool(r["false_done"]) for r in runs),
        "collisions": sum(int(r["route"]["collisions"]) for r in runs),
        "lateral_rms_m_worst": max(lat_rms) if lat_rms else None,
        "lateral_max_m_worst": max(lat_max) if lat_max else None,
        "mean_speed_ratio_min": min(speed) if speed else None,
        "mean_speed_ratio_median": float(np.median(speed)) if speed else None,
        "position_error_m_median": pos[len(pos) // 2] if pos else None,
        "position_error_m_max_ok": pos[-1] if pos else None,
        "keys_reached_min": min(r["route"]["keys_reached"] for r in runs) if runs else 0,
    }


def format_table(result: dict) -> str:
    s, spec = result["summary"], result["spec"]

    def cm(v):
        return "n/a" if v is None else f"{100 * v:.1f} cm"

    lines = [
        f"route {result['route']} in {result['scenario']}: {s['repeats']} repeats from starts "
        + (
            f"within {spec['radius_m']:g} m of points along the route, any heading"
            if spec.get("along")
            else f"within {spec['radius_m']:g} m and +/-{spec['heading_spread_deg']:g} deg"
        ),
        f"  within {100 * spec['tol_position_m']:g} cm and {spec['tol_heading_deg']:g} deg at "
        f"the last key: {s['within_tolerance']} of {s['repeats']}   verdicts {s['verdicts']}",
        f"  false DONE {s['false_done']}   collisions {s['collisions']}   keys reached (least) "
        f"{s['keys_reached_min']}",
        f"  lateral deviation: worst RMS {cm(s['lateral_rms_m_worst'])}, worst max "
        f"{cm(s['lateral_max_m_worst'])}",
        "  mean speed against the teach run: least "
        + ("n/a" if s["mean_speed_ratio_min"] is None else f"{s['mean_speed_ratio_min']:.2f}")
        + ", median "
        + (
            "n/a" if s["mean_speed_ratio_median"] is None else f"{s['mean_speed_ratio_median']:.2f}"
        ),
    ]
    if s["position_error_m_median"] is not None:
        lines.append(
            f"  final error (within tolerance): median {1000 * s['position_error_m_median']:.2f}"
            f" mm, max {1000 * s['position_error_m_max_ok']:.2f} mm"
        )
    return "\n".join(lines)
