"""Score the tracker's initial matching against the renderer's ground truth."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from episervo.frames import world_to_mirror
from episervo.tracking import PanoramicTracker

from .render import CatadioptricRenderer
from .render.hall import SceneAtlas
from .scenario import Scenario


def clear_of_pillars(scene: SceneAtlas, start, goal, clearance: float = 1.0) -> bool:
    """True if the straight path start -> goal keeps ``clearance`` metres (plus the radius)
    from every pillar: the controller has no obstacle avoidance, it drives the baseline."""
    ax, ay = start[0], start[1]
    bx, by = goal[0], goal[1]
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    for qx, qy, r in scene.pillar_xyr:
        t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((qx - ax) * dx + (qy - ay) * dy) / L2))
        if math.hypot(ax + t * dx - qx, ay + t * dy - qy) < r + clearance:
            return False
    return True


def random_clear_starts(
    scene: SceneAtlas, goal, n: int, half_extent: float, rng: np.random.Generator
) -> np.ndarray:
    """(n, 3) start poses uniform in the square around ``goal``, any heading, whose path to
    the goal is clear of pillars (rejection sampling, bounded)."""
    out = []
    sc = scene.scene
    for _ in range(200 * n):
        x, y = rng.uniform(-half_extent, half_extent, 2) + np.array(goal[:2])
        th = math.pi - rng.uniform(0, 2 * math.pi)
        inside = abs(x) < sc.half_x - 1.5 and abs(y) < sc.half_y - 1.5
        if inside and clear_of_pillars(scene, (x, y), goal):
            out.append((x, y, th))
            if len(out) == n:
                break
    return np.array(out).reshape(-1, 3)


@dataclass(kw_only=True)
class PairScore:
    pose: tuple
    n_pairs: int
    within_2px: float
    median_px: float
    p95_px: float
    status: str

    def ok(self, min_pairs: int = 40, precision: float = 0.95) -> bool:
        return self.n_pairs >= min_pairs and self.within_2px >= precision


def score_initial_match(
    renderer: CatadioptricRenderer, tracker: PanoramicTracker, goal, pose, image=None
) -> PairScore:
    """Initial matching from the desired image (at ``goal``) to the image at ``pose``
    (``image``, default: rendered); each pair's error is the distance from the matched
    current pixel to where the desired pixel's ground-truth world point projects in the
    current view."""
    cam, h = renderer.camera, renderer.height
    tracker.reset()
    m = tracker.step(renderer.render(pose) if image is None else image)
    if m.n == 0:
        return PairScore(
            pose=tuple(pose),
            n_pairs=0,
            within_2px=0.0,
            median_px=math.nan,
            p95_px=math.nan,
            status=m.status.value,
        )
    W = renderer.world_points(goal, m.desired_px)
    proj = cam.project(world_to_mirror(W, pose, h))
    err = np.linalg.norm(proj - m.current_px, axis=1)
    err = np.where(np.isfinite(err), err, np.inf)
    return PairScore(
        pose=tuple(float(v) for v in pose),
        n_pairs=m.n,
        within_2px=float(np.mean(err < 2.0)),
        median_px=float(np.median(err)),
        p95_px=float(np.percentile(err, 95)),
        status=m.status.value,
    )


def evaluate(
    scenario: Scenario, poses: int = 50, seed: int = 1, half_extent: float = 10.0, progress=None
) -> dict:
    from .virtual_camera import VirtualCamera

    vcam = VirtualCamera(scenario)  # the scenario's realism: taught and run images
    rend, scene = vcam.renderer, vcam.renderer.scene
    trk = PanoramicTracker(vcam.camera, vcam.desired_image(scenario.goal), seed=seed)

    def score(p):
        return score_initial_match(rend, trk, scenario.goal, p, vcam.image(p, still=True))

    paper = score(scenario.start)
    starts = random_clear_starts(
        scene, scenario.goal, poses, half_extent, np.random.default_rng(seed)
    )
    scores = []
    for k, p in enumerate(starts, 1):
        scores.append(score(p))
        if progress:
            progress(k, len(starts))
    ok = [s for s in scores if s.ok()]
    prec = [s.within_2px for s in scores if s.n_pairs]
    return {
        "scenario": scenario.name,
        "realism": dataclasses.asdict(scenario.realism),
        "desired_features": int(len(trk.desired_kp)),
        "start": paper.__dict__ | {"ok": paper.ok()},
        "random": {
            "poses": len(scores),
            "success_rate": len(ok) / max(1, len(scores)),
            "precision_median": float(np.median(prec)) if prec else math.nan,
            "pairs_median": float(np.median([s.n_pairs for s in scores])),
            "median_error_px": float(np.nanmedian([s.median_px for s in scores])),
            "criteria": ">= 40 verified pairs and >= 95 % within 2 px",
        },
        "poses": [s.__dict__ | {"ok": s.ok()} for s in scores],
    }


def evaluate_each_imperfection(
    scenario: Scenario, preset: str, poses: int, seed: int, half_extent: float, progress=None
) -> list[dict]:
    """The tracker's initial matching with no imperfection, with each imperfection of
    ``preset`` alone, and with all of them: one row each (name, success rate, pairs, error)."""
    from .render.realism import PRESETS, Realism

    full = PRESETS[preset]
    cases = [("none", Realism())]
    for f in dataclasses.fields(Realism):
        v = getattr(full, f.name)
        if v != f.default:
            cases.append((f.name, Realism(**{f.name: v})))
    cases.append((f"all of {preset}", full))
    rows = []
    for name, r in cases:
        res = evaluate(scenario.with_realism(r), poses, seed, half_extent)
        rnd = res["random"]
        rows.append(
            {
                "imperfection": name,
                "success_rate": rnd["success_rate"],
                "pairs_median": rnd["pairs_median"],
                "precision_median": rnd["precision_median"],
                "median_error_px": rnd["median_error_px"],
                "start_ok": res["start"]["ok"],
            }
        )
        if progress:
            progress(len(rows), len(cases))
    return rows
