"""Routes in process: teach a route by driving a smooth path through via points (issue 27;
when a key is taken is :mod:`episervo.route.keys`; the repeat is :mod:`.route_repeat`).

Teach: the robot follows the via points at ``speed`` m/s, its heading turning with the path
(rate-limited, as a person drives a robot forward), one frame every 1 / rate_hz s. At each
frame the view is compared with the last key (:func:`episervo.route.key_due`): ideal features
count the scene points both see; rendered features run the OpenCV tracker against the last
key's image. The route folder keeps each key's rendered image, its pose (odometry = the
ground truth in simulation) and what chose it, plus ``truth_path.csv``, the teach run's
ground-truth path (simulation only: the lateral deviation of a repeat is measured from it).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from episervo.errors import ConfigError
from episervo.frames import wrap_angle
from episervo.route import KeyPolicy, key_due
from episervo.route.folder import Route, RouteKey, save_route, save_truth_path
from episervo.route.keys import chord_deviation

from .scenario import Scenario

#: the teach run's heading turns at most this fast, rad/s
TEACH_OMEGA_MAX = 0.8


# ---------------------------------------------------------------------- the teach path
def path_poses(via, speed: float, rate_hz: float, omega_max: float = TEACH_OMEGA_MAX):
    """(T, 3) poses (x m, y m, theta rad) one frame apart along the polyline ``via`` ((P, 2)
    metres, P >= 2) at ``speed`` m/s. Corners are rounded by averaging the position over
    +/- 0.3 m of path; the heading follows the path's direction, turning at most
    ``omega_max`` rad/s (starting along the first leg)."""
    v = np.asarray(via, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 2 or not np.isfinite(v).all():
        raise ConfigError(f"via must be at least two finite [x, y] points, got {via!r}", key="via")
    seg = np.diff(v, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    length = float(cum[-1])
    if length <= 0:
        raise ConfigError("via: the points are all the same place", key="via")
    step = speed / rate_hz
    s = np.arange(0.0, length + 1e-9, step)
    if s[-1] < length:
        s = np.append(s, length)
    offsets = np.linspace(-0.3, 0.3, 13)
    ss = np.clip(s[:, None] + offsets[None, :], 0.0, length)
    xy = np.stack(
        [np.interp(ss, cum, v[:, 0]).mean(axis=1), np.interp(ss, cum, v[:, 1]).mean(axis=1)], 1
    )
    d = np.diff(xy, axis=0, append=xy[-1:] + (xy[-1:] - xy[-2:-1]))
    want = np.arctan2(d[:, 1], d[:, 0])
    th = np.empty(len(s))
    th[0] = math.atan2(seg[0, 1], seg[0, 0])
    dmax = omega_max / rate_hz
    for i in range(1, len(s)):
        th[i] = th[i - 1] + float(np.clip(wrap_angle(want[i] - th[i - 1]), -dmax, dmax))
    return np.column_stack([xy, np.vectorize(wrap_angle)(th)])


def path_length(xy: np.ndarray) -> float:
    """Length of a (T, >=2) path of positions, metres."""
    d = np.diff(np.asarray(xy)[:, :2], axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum())


# ---------------------------------------------------------------------- teaching
class _ViewCompare:
    """How much of the last key the current view still shares: ideal features by the scene
    points both see, rendered ones by the tracker's pairs against the key image."""

    def __init__(self, scenario: Scenario, features: str, rng: np.random.Generator):
        from .features import IdealFeatures
        from .scenario import tracker_config_for
        from .virtual_camera import VirtualCamera

        self.kind = features
        self.vcam = VirtualCamera(scenario, rng=rng)
        self.cfg = tracker_config_for(scenario)
        self.seed = scenario.run.seed
        self.ideal = IdealFeatures(scenario, self.vcam.camera, rng) if features == "ideal" else None

    def key(self, pose) -> tuple[np.ndarray, int]:
        """A key at ``pose``: its image (what the camera delivers, taught lighting) and how
        many features it has."""
        img = self.vcam.desired_image(pose)
        if self.ideal is not None:
            self._key_px = self.ideal.observe(pose)
            return img, int(np.isfinite(self._key_px[:, 0]).sum())
        from episervo.tracking import PanoramicTracker

        self.tracker = PanoramicTracker(self.vcam.camera, img, self.cfg, seed=self.seed)
        # what the tracker pairs at the key itself (it keeps a bounded number of tracks,
        # fewer than the key's features): the count the shared pairs are a fraction of
        return img, self.tracker.step(self.vcam.image(pose)).n

    def shared(self, pose) -> int:
        if self.ideal is not None:
            cur = self.ideal.observe(pose)
            return int((np.isfinite(cur[:, 0]) & np.isfinite(self._key_px[:, 0])).sum())
        return self.tracker.step(self.vcam.image(pose)).n


def teach_route(
    scenario: Scenario,
    via,
    out: str | Path,
    *,
    features: str = "rendered",
    speed: float = 0.4,
    policy: KeyPolicy | None = None,
    name: str = "",
    progress: Callable[[str], None] | None = None,
) -> Route:
    """Drive the path through ``via`` in ``scenario``'s world and write the route it teaches
    to ``out``. Returns the Route (with its images)."""
    policy = policy or KeyPolicy()
    poses = path_poses(via, speed, scenario.run.rate_hz)
    cmp_ = _ViewCompare(scenario, features, np.random.default_rng(scenario.run.seed))
    keys: list[RouteKey] = []
    images: list[np.ndarray] = []
    dt = 1.0 / scenario.run.rate_hz
    travelled, n_key, i_key, last_print = 0.0, 0, 0, 0.0

    def take(i: int, why: str) -> None:
        nonlocal n_key, travelled, i_key
        img, n_key = cmp_.key(poses[i])
        pose = tuple(float(c) for c in poses[i])
        keys.append(
            RouteKey(
                image=f"key_{len(keys):03d}.png",
                t_s=i * dt,
                pose_odom=pose,
                pose_truth=pose,
                chosen=why,
            )
        )
        images.append(img)
        travelled, i_key = 0.0, i

    take(0, "start")
    for i in range(1, len(poses)):
        travelled += math.hypot(*(poses[i, :2] - poses[i - 1, :2]))
        last = i == len(poses) - 1
        chord = chord_deviation(poses[i_key : i + 1, :2])
        why = (
            "end of the route"
            if last
            else key_due(cmp_.shared(poses[i]), n_key, travelled, policy, chord)
        )
        if why:
            take(i, why)
        if progress and (time.perf_counter() - last_print > 0.5 or last):
            last_print = time.perf_counter()
            progress(f"teach: {i * dt:6.1f} s, {len(keys)} keys, {travelled:4.2f} m since the last")
    route = Route(
        name=name or Path(out).name,
        keys=keys,
        camera=cmp_.vcam.camera,
        features=features,
        scenario=scenario.name,
        length_m=path_length(poses),
        teach_time_s=(len(poses) - 1) * dt,
        images=images,
    )
    save_route(route, out)
    save_truth_path(out, np.arange(len(poses)) * dt, poses)
    return route


def lateral_deviation(xy: np.ndarray, taught: np.ndarray) -> np.ndarray:
    """(T,) distance of each (T, 2) position to the nearest point of the (P, 2) taught
    polyline, metres (over the whole polyline: where a route passes one place twice, the
    nearer pass)."""
    a, b = taught[:-1], taught[1:]
    ab = b - a
    L2 = np.maximum((ab**2).sum(1), 1e-18)
    out = np.empty(len(xy))
    for i in range(0, len(xy), 256):  # bounded memory: 256 x P at a time
        p = xy[i : i + 256, None, :]
        t = np.clip(((p - a) * ab).sum(2) / L2, 0.0, 1.0)
        d = p - (a + t[..., None] * ab)
        out[i : i + 256] = np.sqrt((d**2).sum(2)).min(1)
    return out
