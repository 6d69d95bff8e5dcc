"""The camera head's lean on its mount, from turns in place: they turn every ray about the axis.

The controller and the verification take the mirror's axis for the robot's vertical. A real
head leans on its mount: with R the rotation from the mirror frame to the robot's axes
(``R_robot_mirror``), the ray of a scene point seen in the mirror frame is ``R^T`` of its ray
in the robot's axes. When the robot turns in place by theta about its vertical z, every ray
in the robot's axes turns by ``Rz(-theta)``, so in the mirror frame every ray turns by

    Q = R^T Rz(-theta) R,   a rotation about R^T z: the robot's vertical in the mirror frame.

The corners of two frames of a turn give Q (the rotation that best maps the first frame's unit
rays onto the second's, :func:`rotation_between`), its axis the vertical, and the vertical the
lean (:func:`robot_from_mirror`). A translation between the two frames shifts near and far
points differently, which no rotation explains: the pair is then refused by its residual.
:class:`Leveller` does this on the tracker's frames as they come, with no knowledge of the
commands, and gives ``R_robot_mirror`` once the lean is measured and large enough to matter.
It follows corners of its own (LK, all around the mirror), not the tracker's pairs: until
the lean is known, the verification keeps the pairs of the few sectors where it does not
show, and over a narrow fan a translation looks like a turn about a horizontal axis.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

import cv2

from ..camera import Camera
from ..frames import axis_rotation
from .flow import lk

#: the corners are followed on every FOLLOW_EVERY-th image (half the cost; LK's pyramid takes
#: two frames' motion); attempts every EVERY_FRAMES followed images, over the gaps LAGS
#: (in followed images: 20 to 240 frames)
FOLLOW_EVERY = 2
EVERY_FRAMES = 5
LAGS = (5, 10, 20, 40, 60)
#: a pair of frames is one turn in place when its rays fit one rotation to this RMS, rad,
#: plus MAX_RMS_PER_RAD per radian turned: corners followed frame to frame through a turn
#: drift along their motion (LK's window turns with the image), about 1 % of it
MAX_RMS_RAD = 3e-3
MAX_RMS_PER_RAD = 0.02
#: ... by at least this many tracks, and this share of those the two frames share
MIN_TRACKS = 12
MIN_INLIER_SHARE = 0.7
#: and when it turned at least this much (the axis error is the rays' error over the angle)
MIN_TURN_RAD = math.radians(4.0)
#: turns measured before the lean is trusted; after SETTLED_TURNS no more corners are followed
MIN_TURNS = 3
SETTLED_TURNS = 15
#: corners followed, spread over AZIMUTH_BINS sectors; fewer than MIN_CORNERS: new ones added
CORNERS = 96
AZIMUTH_BINS = 12
MIN_CORNERS = 64
#: images between two top-ups (a corner detection costs a few LK steps)
SEED_EVERY = 20
#: the tracks must surround the robot (|mean of their azimuths' unit vectors| at most this):
#: over a few sectors a translation looks like a turn about a horizontal axis, all around
#: it does not (the residual shows it)
MAX_AZIMUTH_RESULTANT = 0.5
#: a turn whose axis leans more than this is no turn in place of a sound mount
MAX_LEAN_RAD = math.radians(5.0)


def rotation_between(u1: np.ndarray, u2: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """(3, 3) rotation Q minimising sum w |u2 - Q u1|^2 (Kabsch) for (N, 3) unit rays u1, u2
    of the same points in two frames, (N,) weights ``w`` (default 1)."""
    H = (u1 if w is None else u1 * w[:, None]).T @ u2
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def rotation_axis_angle(Q: np.ndarray) -> tuple[np.ndarray, float]:
    """((3,) unit axis, angle in [0, pi] rad) of the rotation Q."""
    v = np.array([Q[2, 1] - Q[1, 2], Q[0, 2] - Q[2, 0], Q[1, 0] - Q[0, 1]])
    angle = math.atan2(0.5 * float(np.linalg.norm(v)), 0.5 * (float(np.trace(Q)) - 1.0))
    n = float(np.linalg.norm(v))
    return (v / n if n > 0 else np.array([0.0, 0.0, 1.0])), angle


def robot_from_mirror(up: np.ndarray) -> np.ndarray:
    """(3, 3) R_robot_mirror: the smallest rotation taking ``up`` ((3,) the robot's vertical
    in the mirror frame, any norm, z > 0) to (0, 0, 1); its rotation about the vertical is
    zero (a head turned about its own axis is a heading offset, which the goal image holds)."""
    a = up / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(a, z)
    s, c = float(np.linalg.norm(v)), float(a @ z)
    if s < 1e-15:
        return np.eye(3)
    return axis_rotation(v / s, math.atan2(s, c))


def upright_pixels(camera: Camera, R_robot_mirror: np.ndarray, px: np.ndarray) -> np.ndarray:
    """(N, 2) pixels of the leaning head -> (N, 2) pixels where an upright head of the same
    calibration at the same place sees the same rays (their ray in the robot's axes); NaN
    rows stay NaN. Beyond the rim they are left for the reader's own rim test."""
    x = camera.back_project(px)
    return camera.pixel_from_direction(x @ R_robot_mirror.T)


def turn_axis(u1: np.ndarray, u2: np.ndarray) -> tuple[np.ndarray, float, float, int] | None:
    """The rotation of one turn in place from (N, 3) unit rays of the same tracks in two
    frames (mirror frame): ((3,) axis with z > 0, angle rad, RMS residual rad, inliers), or
    None when no rotation fits (a translation, too few tracks, too small a turn)."""
    n = len(u1)
    if n < MIN_TRACKS:
        return None
    az = np.arctan2(u1[:, 1], u1[:, 0])
    res = math.hypot(float(np.mean(np.cos(az))), float(np.mean(np.sin(az))))
    if res > MAX_AZIMUTH_RESULTANT:
        return None
    w = np.ones(n)
    for _ in range(3):  # refit on the rays the rotation explains (wrong tracks drop out)
        Q = rotation_between(u1, u2, w)
        r = np.linalg.norm(u2 - u1 @ Q.T, axis=1)
        w = (r <= 3.0 * float(np.median(r)) + 2e-4).astype(float)
    k = int(w.sum())
    if k < max(MIN_TRACKS, MIN_INLIER_SHARE * n):
        return None
    rms = math.sqrt(float(np.sum(w * r * r)) / k)
    axis, angle = rotation_axis_angle(Q)
    axis = axis if axis[2] > 0 else -axis
    if (
        rms > MAX_RMS_RAD + MAX_RMS_PER_RAD * angle
        or angle < MIN_TURN_RAD
        or math.acos(min(axis[2], 1.0)) > MAX_LEAN_RAD
    ):
        return None
    return axis, angle, rms, k


@dataclass(frozen=True)
class LevelEstimate:
    """What the leveller measured: tilt_deg (the lean of the mirror axis from the robot's
    vertical), sigma_deg its 1-sigma, towards_deg the azimuth it leans towards (mirror
    frame), turns (frame pairs measured), applied (R_robot_mirror is in use)."""

    tilt_deg: float = math.nan
    sigma_deg: float = math.nan
    towards_deg: float = math.nan
    turns: int = 0
    applied: bool = False

    def status(self) -> dict:
        """The fields for a JSON status: numbers, None for what is not measured yet."""
        out = dataclasses.asdict(self)
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in out.items()
        }


class Leveller:
    """Measures the head's lean from the corners it follows through turns in place (see the
    module).

    camera: the calibration (its rays). min_tilt_deg: a lean below this, or within 3 sigma
    of zero, is not applied (an upright head keeps the identity, bit for bit). mask: (H, W)
    uint8, where corners are looked for (the tracker's detection ring). :meth:`observe_image`
    takes each frame; :attr:`R_robot_mirror` is None until a lean is applied, then the
    (3, 3) rotation from the mirror frame to the robot's axes.
    """

    def __init__(self, camera: Camera, min_tilt_deg: float, mask: np.ndarray | None = None):
        self.camera = camera
        self.min_tilt_deg = min_tilt_deg
        self.mask = mask
        self._recent: collections.deque = collections.deque(maxlen=max(LAGS) + 1)
        self._frame = 0
        self._next_id = 0
        self.forget_tracks()
        self._lean: list[np.ndarray] = []  # each turn's (2,) lean, small-angle, rad
        self._weight: list[float] = []
        self.R_robot_mirror: np.ndarray | None = None
        self.estimate = LevelEstimate()
        self._told = False

    @property
    def settled(self) -> bool:
        """Enough turns measured: no more corners are followed (nothing more to pay)."""
        return len(self._lean) >= SETTLED_TURNS

    def news(self) -> str:
        """Once, when the lean is first applied, a line that says so (for a log); else ""."""
        e = self.estimate
        if not e.applied or self._told:
            return ""
        self._told = True
        return (
            f"the camera head leans {e.tilt_deg:.2f} deg (+- {e.sigma_deg:.2f}, from {e.turns} "
            f"turns in place) towards {e.towards_deg:.0f} deg of the mirror frame; verifying "
            "in the robot's axes"
        )

    def forget_tracks(self) -> None:
        """The image stream starts again (a new tracker): the corners are looked for afresh
        (the lean stays)."""
        self._recent.clear()
        self._ids, self._px = np.zeros(0, np.int64), np.zeros((0, 2))
        self._last: np.ndarray | None = None
        self._images = 0
        self._seeded = 0  # the image of the last top-up

    def observe_image(self, gray: np.ndarray, cfg) -> None:
        """One frame: (H, W) uint8 ``gray``, after the last one given (since
        :meth:`forget_tracks`); cfg: the tracker's config (its LK fields). Every
        FOLLOW_EVERY-th image, the corners are followed by LK from the last image followed
        (the lost ones dropped), topped up when fewer than MIN_CORNERS remain (at most every
        SEED_EVERY images), and :meth:`observe`-d."""
        if self.settled:
            return
        self._images += 1
        if self._last is not None and self._images % FOLLOW_EVERY:
            return
        if self._last is not None and len(self._px):
            p1, ok, _ = lk(cfg, self._last, gray, self._px, None)
            self._ids, self._px = self._ids[ok], p1[ok]
        self._last = gray
        n = len(self._px)
        if n < MIN_TRACKS or (n < MIN_CORNERS and self._images >= self._seeded + SEED_EVERY):
            self._seeded = self._images
            self._add_corners(gray)
        self.observe(self._ids, self._px)

    def _add_corners(self, gray: np.ndarray) -> None:
        """New corners in the sectors that have fewest, up to CORNERS / AZIMUTH_BINS each."""
        found = cv2.goodFeaturesToTrack(gray, 4 * CORNERS, 0.01, 12, mask=self.mask)
        if found is None:
            return
        new = found.reshape(-1, 2).astype(np.float64)  # strongest first
        c = self.camera
        per = CORNERS // AZIMUTH_BINS

        def bins(px):
            az = np.arctan2((px[:, 1] - c.cy) / c.fy, (px[:, 0] - c.cx) / c.fx)
            return ((az + math.pi) / (2 * math.pi) * AZIMUTH_BINS).astype(int) % AZIMUTH_BINS

        room = per - np.bincount(bins(self._px), minlength=AZIMUTH_BINS)[:AZIMUTH_BINS]
        take = np.zeros(len(new), bool)
        for i, b in enumerate(bins(new)):
            if room[b] > 0:
                take[i], room[b] = True, room[b] - 1
        k = int(take.sum())
        self._ids = np.concatenate([self._ids, self._next_id + np.arange(k)])
        self._px = np.concatenate([self._px, new[take]])
        self._next_id += k

    def observe(self, ids: np.ndarray, px: np.ndarray) -> None:
        """One frame's corners: (N,) ids, (N, 2) pixels (what :meth:`observe_image` gives)."""
        self._frame += 1
        self._recent.append((ids.copy(), px.copy()))
        if self._frame % EVERY_FRAMES or len(ids) < MIN_TRACKS:
            return
        best = None
        for lag in LAGS:
            if lag >= len(self._recent):
                break
            old_ids, old_px = self._recent[-1 - lag]
            common, i_new, i_old = np.intersect1d(ids, old_ids, return_indices=True)
            if len(common) < MIN_TRACKS:
                break
            u2 = self._rays(px[i_new])
            u1 = self._rays(old_px[i_old])
            ok = np.isfinite(u1[:, 0]) & np.isfinite(u2[:, 0])
            got = turn_axis(u1[ok], u2[ok])
            if got is not None and (best is None or got[1] > best[1]):
                best = got
        if best is not None:
            axis, angle, rms, k = best
            self._lean.append(axis[:2] / axis[2])
            # the information of the turn's axis: tracks x angle^2 / ray variance
            self._weight.append(k * angle * angle / max(rms, 2e-4) ** 2)
            self._update()

    def _rays(self, px: np.ndarray) -> np.ndarray:
        x = self.camera.back_project(px)
        return x / np.linalg.norm(x, axis=1, keepdims=True)

    def _update(self) -> None:
        """The lean from the turns so far: their weighted mean, once again without the turns
        farther than 3 spreads from it (a turn read during a slow translation)."""
        lean, w = np.array(self._lean), np.array(self._weight)
        keep = np.ones(len(w), bool)
        for _ in range(2):
            centre = (lean[keep] * w[keep, None]).sum(axis=0) / w[keep].sum()
            d = np.linalg.norm(lean - centre, axis=1)
            spread = math.sqrt(float(np.sum(w[keep] * d[keep] ** 2) / w[keep].sum()))
            keep = d <= max(3.0 * spread, math.radians(0.05))
        n = int(keep.sum())
        sigma = math.degrees(spread / math.sqrt(max(n - 1, 1)))
        tilt = math.degrees(math.atan(float(np.hypot(*centre))))
        towards = math.degrees(math.atan2(-centre[1], -centre[0]))
        if n >= MIN_TURNS and tilt >= self.min_tilt_deg and tilt > 3.0 * sigma:
            self.R_robot_mirror = robot_from_mirror(np.array([centre[0], centre[1], 1.0]))
        self.estimate = LevelEstimate(tilt, sigma, towards, n, self.R_robot_mirror is not None)


__all__ = [
    "LevelEstimate",
    "Leveller",
    "robot_from_mirror",
    "rotation_axis_angle",
    "rotation_between",
    "turn_axis",
    "upright_pixels",
]
