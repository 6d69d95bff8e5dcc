"""Panoramic feature tracker: initial matching, LK tracking, geometric verification.

Pipeline per frame (all pixel coordinates in the catadioptric image):
1. No tracks yet (or too few): detect SIFT features in the current image inside the mirror
   ring, match them to the desired image's SIFT features (Lowe ratio test, mutual best), and
   keep the pairs that agree with one planar essential matrix (RANSAC on back-projected mirror
   points, :func:`episervo.epipolar.ransac_essential`).
2. Otherwise: pyramidal Lucas-Kanade from the previous image with a forward-backward check.
   Once the current and desired views look alike (median displacement below
   ``anchor_px``), points are tracked from the *desired* image instead (initial guess: the
   last position), which removes the drift that frame-to-frame tracking accumulates: at the
   goal the pairs coincide to LK's precision.
3. Every frame the pairs are re-verified against one planar E; outliers are dropped.
4. Re-detection, by matching the current image against the desired image again:
   - fewer than ``replenish_below`` pairs: the desired features not tracked are added (at
     most every ``replenish_every`` frames while there are 8 pairs or more);
   - tracks lost suddenly (an occlusion: a person walking by): fewer than
     ``redetect_share`` of the most pairs of the last ``redetect_window`` frames; then every
     ``redetect_every`` frames, up to ``redetect_tries`` times, until half of the features
     lost are tracked again (a slow loss as the view changes is left to the rule above);
   - every ``refresh_every`` frames while tracking frame to frame (where tracks drift): a
     track whose fresh match lies between ``drift_px`` and ``drift_max_px`` from it is moved
     to the match (``drift_corrected``).

States: OK, DEGRADED (fewer than ``wanted`` pairs), LOST (fewer than 8). A frame never raises:
bad images (wrong size, wrong type, blank) give LOST with a reason.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera
from ..errors import ConfigError
from ..params import check_fields, param
from .flow import lk, track_frame
from .matching import detect, match_desired, ring_mask
from .redetection import Redetection
from .levelling import Leveller, upright_pixels
from .spread import spread_keep
from .tracks import MATCHED_QUALITY, Matches, Tracks, TrackerStatus
from .verification import verify


REDETECTION_COUNTS = (
    "rematch_few_pairs",
    "rematch_tracks_lost",
    "rematch_refresh",
    "drift_corrected",
)


#: why a tracker parameter cannot change while it runs
_AT_START = "is read at start (and at each teach)"


def _p(default, doc, unit="", **kw):
    return param(default, doc, unit, why=_AT_START, **kw)


@dataclass(frozen=True, kw_only=True)
class TrackerConfig:
    """The tracker's parameters (the pipeline: the module docstring; each field's meaning,
    unit and range is declared with it, docs/parameters.md lists them).

    A few trade-offs behind the defaults: lk_min_levels below lk_levels costs a third of
    LK's time on clean images but is off by default, since with harsh imperfections coarse
    levels keep tracks true (the harsh warehouse sweep gave 13/20 with lk_min_levels 1,
    against 18/20 with all levels). max_pairs: LK, the verification and the controller cost
    in proportion to the pairs, while the error of a mean over N pairs falls only as
    1/sqrt(N): in the paper world a start matches 600-800 pairs, and 250 make the
    in-process loop 30 % faster with the same final error."""

    max_features: int = _p(800, "SIFT features per current image when replenishing", ge=1)
    initial_features: int = _p(
        2400,
        "SIFT features in the desired image, and in the current image while there are fewer "
        "than 8 tracks (a start far from the goal, or after a loss)",
        ge=1,
    )
    wanted: int = _p(60, "pairs for OK (fewer: DEGRADED)", ge=8)
    replenish_below: int = _p(
        80, "match against the desired image again when fewer pairs than this", ge=0
    )
    replenish_every: int = _p(
        5,
        "with 8 pairs or more, re-match at most every this many frames (each costs a SIFT "
        "detection)",
        "frames",
        ge=1,
    )
    ratio: float = _p(0.8, "Lowe's ratio test of the SIFT matching", gt=0, le=1)
    ransac_threshold_rad: float = _p(
        4e-3,
        "epipolar tolerance of the geometric verification (about 1.3 px at the horizon of the "
        "default camera)",
        "rad",
        gt=0,
    )
    ransac_iterations: int = _p(2000, "RANSAC iterations of the verification", ge=1)
    level: bool = _p(
        True,
        "measure the head's lean from corners followed through turns in place, then verify "
        "and give the pairs in the robot's axes (episervo.tracking.levelling)",
    )
    level_min_tilt_deg: float = _p(
        0.3,
        "a measured lean below this (or within 3 sigma of 0) is not applied (an upright head "
        "reads up to 0.22 deg: the drift of LK through a turn)",
        "deg",
        ge=0,
    )
    lk_window: int = _p(21, "Lucas-Kanade window", "px", ge=3)
    lk_levels: int = _p(3, "Lucas-Kanade pyramid levels", ge=0)
    lk_motion_margin: float = _p(
        3.0,
        "lk_min_levels < lk_levels: frame to frame, the levels the last frame's largest "
        "displacement times this needs",
        gt=0,
    )
    lk_min_levels: int = _p(
        3,
        "below lk_levels: frame to frame only as many levels as the motion needs (at least "
        "this many); the points that fail are tracked again with all",
        ge=0,
    )
    anchored_levels: int = _p(
        1, "pyramid levels when tracking from the desired image (a few pixels of motion)", ge=0
    )
    fb_max_px: float = _p(0.5, "forward-backward tolerance of LK", "px", gt=0)
    fb_levels: int = _p(
        0,
        "pyramid levels above the image for LK's backward pass (0: the image alone, whose "
        "window still reaches 10 px)",
        ge=0,
    )
    anchor_px: float = _p(
        12.0,
        "track from the desired image once the median displacement to it is below this (no "
        "drift at the goal)",
        "px",
        ge=0,
    )
    ring_margin_px: float = _p(6.0, "detect this far inside the mirror rim", "px", ge=0)
    inner_radius_px: float = _p(
        120.0, "detect outside this radius (the blurred floor below the robot)", "px", ge=0
    )
    redetect_share: float = _p(
        0.75,
        "tracks lost suddenly (an occlusion): re-match when fewer than this share of the most "
        "pairs of the last redetect_window frames",
        gt=0,
        le=1,
    )
    redetect_window: int = _p(15, "window of the sudden-loss test", "frames", ge=1)
    redetect_every: int = _p(
        10, "after a sudden loss, re-match every this many frames", "frames", ge=1
    )
    redetect_tries: int = _p(
        6, "re-matches after a sudden loss, until half the features lost are back", ge=0
    )
    refresh_every: int = _p(
        90,
        "while tracking frame to frame, re-match every this many frames and move drifted "
        "tracks to their fresh match (0: off)",
        "frames",
        ge=0,
    )
    drift_px: float = _p(
        1.5, "refresh: a track this far from its fresh match has drifted", "px", ge=0
    )
    drift_max_px: float = _p(
        8.0, "refresh: farther than this, the fresh match is another feature", "px", gt=0
    )
    max_pairs: int = _p(
        250,
        "pairs kept at most (0: all; else at least replenish_below); a matching adds those "
        "filling the emptiest azimuth sectors first, tracked pairs are never dropped for it",
        ge=0,
    )
    spread_bins: int = _p(36, "azimuth sectors of the max_pairs spread", ge=1)

    def __post_init__(self):
        check_fields(self)
        if self.max_pairs and self.max_pairs < self.replenish_below:
            raise ConfigError(
                f"must be 0 (all) or at least replenish_below ({self.replenish_below}): below "
                f"it the tracker would match again forever; got {self.max_pairs}",
                key="max_pairs",
            )


class PanoramicTracker:
    """Tracks the desired image's features through a stream of current images.

    camera: calibration (for the mirror mask and the geometric verification).
    desired: the target image, (H, W) uint8 mono or (H, W, 3) BGR, of the camera's size.
    match_threads: OpenCV threads for a SIFT detection (0: the process's setting). The
    detection is the one long step, while which the other nodes of a lockstep pipeline wait:
    two threads halve it where every other frame runs on one; the features are the same.
    leveller: the lean measured by the tracker of an earlier desired image (same camera).

    State between frames: ``tracks`` (:class:`~episervo.tracking.tracks.Tracks`, the
    pairs), the last image, the last frame's largest motion and the re-matching rules'
    memory (:class:`~episervo.tracking.redetection.Redetection`).
    """

    def __init__(
        self,
        camera: Camera,
        desired: np.ndarray,
        config: TrackerConfig | None = None,
        seed: int = 0,
        match_threads: int = 0,
        leveller: Leveller | None = None,
    ):
        if match_threads < 0:
            raise ConfigError(f"match_threads must be >= 0 (0: the process's), got {match_threads}")
        self.match_threads = match_threads
        self.camera = camera
        self.config = cfg = config or TrackerConfig()
        self._rng = np.random.default_rng(seed)
        self.mask = ring_mask(camera, cfg.ring_margin_px, cfg.inner_radius_px)
        gray, why = self._to_gray(desired)
        if gray is None:
            raise ConfigError(f"desired image: {why}")
        self.desired = gray
        self._sift = cv2.SIFT_create(nfeatures=cfg.max_features)
        self._sift_initial = cv2.SIFT_create(nfeatures=cfg.initial_features)
        kp, des = detect(self._sift_initial, gray, self.mask, match_threads)
        self.desired_kp = np.array([k.pt for k in kp], np.float64).reshape(-1, 2)
        self.desired_des = des if des is not None else np.zeros((0, 128), np.float32)
        #: the head's lean measured from the turns so far (None: tracker.level off); a new
        #: desired image keeps what an earlier tracker measured (``leveller``)
        self.leveller = (
            (leveller or Leveller(camera, cfg.level_min_tilt_deg, self.mask)) if cfg.level else None
        )
        self.reset()

    def reset(self) -> None:
        self.tracks = Tracks.empty()
        self._prev: np.ndarray | None = None
        self.frames = 0
        self.rematches = 0
        # re-detections by reason (rematch_few_pairs, ...) and drift_corrected, since reset
        self.totals: collections.Counter[str] = collections.Counter()
        self.redetection = Redetection(self.config)
        if self.leveller is not None:  # the lean stays; its corners start again
            self.leveller.forget_tracks()
        self._motion_px = np.inf  # the largest track displacement of the last frame (inf: unknown)
        #: this frame's drift corrections: (desired id, (2,) old px, (2,) new px)
        self.corrections: list[tuple[int, np.ndarray, np.ndarray]] = []

    def lean_status(self) -> dict | None:
        """The head's lean as measured (a JSON status' fields), None with tracker.level off."""
        return self.leveller.estimate.status() if self.leveller is not None else None

    def lean_news(self) -> str:
        """Once, when the lean is first applied, a line that says so; else ""."""
        return self.leveller.news() if self.leveller is not None else ""

    # ------------------------------------------------------------------ helpers
    def _to_gray(self, img) -> tuple[np.ndarray | None, str]:
        if not isinstance(img, np.ndarray):
            return None, f"expected a numpy image, got {type(img).__name__}"
        if img.dtype != np.uint8:
            return None, f"expected uint8 pixels, got {img.dtype}"
        c = self.camera
        if img.ndim == 3 and img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if img.ndim != 2 or img.shape != (c.height, c.width):
            return None, f"expected a {c.width}x{c.height} mono or BGR image, got {img.shape}"
        return img, ""

    def _verify(self, md: np.ndarray, ma: np.ndarray) -> np.ndarray:
        """(N,) bool: pairs consistent with one planar essential matrix (and inside the rim)."""
        cfg = self.config
        return verify(
            self.camera,
            md,
            ma,
            threshold_rad=cfg.ransac_threshold_rad,
            iterations=cfg.ransac_iterations,
            rng=self._rng,
            R_robot_mirror=self.leveller.R_robot_mirror if self.leveller else None,
        )

    def _match(
        self, gray: np.ndarray, exclude: np.ndarray, initial: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Descriptor matches (desired index, current pixel) for desired features not in
        ``exclude`` (every one when it is empty): ratio test and mutual best. initial: detect
        the denser feature set."""
        sift = self._sift_initial if initial else self._sift
        kp, des = detect(sift, gray, self.mask, self.match_threads)
        return match_desired(self.desired_des, kp, des, exclude, self.config.ratio)

    # ------------------------------------------------------------------ the frame
    def step(self, image) -> Matches:
        """Track into a new current image; never raises for a bad frame. Stages: follow
        the tracks (LK), match against the desired image again when the rules say so,
        verify the geometry and cap the pairs."""
        gray, why = self._to_gray(image)
        if gray is None:
            self._motion_px = np.inf  # the next frame is two frames' motion away
            return Matches.empty(TrackerStatus.LOST, f"bad frame: {why}")
        self.frames += 1
        self.corrections = []
        if self.leveller is not None:  # its own corners, from the last image
            self.leveller.observe_image(gray, self.config)
        counts = {"dropped_lk": 0, "dropped_geometry": 0, "added": 0}
        anchored = self._follow(gray, counts)
        why = self.redetection.reason(self.tracks.ids, self.frames, anchored)
        if why:
            self._rematch(gray, why, counts)
        self._keep_verified(why, counts)
        self.redetection.recent.append(self.tracks.ids.copy())
        self.totals.update({k: v for k, v in counts.items() if k in REDETECTION_COUNTS})
        self._prev = gray
        return self._matches(counts)

    def _follow(self, gray: np.ndarray, counts: dict) -> bool:
        """LK stage: the tracks into ``gray``, from the desired image once the views look
        alike (median displacement below ``anchor_px``), else from the last image; the
        tracks LK loses are dropped. Returns whether they were followed from the desired
        image (anchored)."""
        cfg = self.config
        t = self.tracks = self.tracks.next_frame()
        if not (len(t) and self._prev is not None):
            self._motion_px = np.inf
            return False
        md = self.desired_kp[t.ids]
        disp = np.median(np.linalg.norm(t.px - md, axis=1))
        if disp < cfg.anchor_px:
            # from the last positions: the motion since the last frame is small
            p1, ok, fb = lk(cfg, self.desired, gray, md, t.px, cfg.anchored_levels)
            # views alike: every true pair is displaced about as little as the median;
            # a pair far beyond it is a wrong match that slipped through verification
            d = np.linalg.norm(p1 - md, axis=1)
            far = d > 3.0 * max(disp, 1.0) + 5.0
            counts["dropped_displacement"] = int(np.count_nonzero(far & ok))
            ok &= ~far
        else:
            p1, ok, fb = track_frame(cfg, self._prev, gray, t.px, self._motion_px)
        moved = np.linalg.norm(p1[ok] - t.px[ok], axis=1)
        self._motion_px = float(moved.max()) if len(moved) else np.inf
        counts["dropped_lk"] = int(np.count_nonzero(~ok))
        self.tracks = t.select(ok).moved(p1[ok], 1.0 / (1.0 + fb[ok]))
        return bool(len(self.tracks)) and bool(disp < cfg.anchor_px)

    def _rematch(self, gray: np.ndarray, why: str, counts: dict) -> None:
        """Matching stage: the desired features matched in ``gray`` join the tracks (not
        those tracked already); on a refresh, tracked ones that drifted move to their match."""
        counts["rematch_" + why] = 1
        refresh = why == "refresh"
        t = self.tracks
        # looking for the features lost or drifted: the denser detector, as at the start
        di, cur = self._match(
            gray,
            np.zeros(0, np.int64) if refresh else t.ids,
            initial=why != "few_pairs" or len(t) < 8,
        )
        if refresh and len(di):  # tracked features: correct the ones that drifted
            fresh = self._correct_drift(di, cur)
            counts["drift_corrected"] = len(self.corrections)
            di, cur = di[fresh], cur[fresh]
        self.rematches += 1
        self.redetection.matched_at = self.frames
        if len(di):
            counts["added"] = len(di)
            self.tracks = t.append(Tracks.matched(di, cur))

    def _correct_drift(self, di: np.ndarray, cur: np.ndarray) -> np.ndarray:
        """Moves each track whose fresh match (desired ids ``di``, (K, 2) pixels ``cur``)
        lies between ``drift_px`` and ``drift_max_px`` from it onto the match, in place,
        noting it in ``corrections``. Returns (K,) bool: the matches of untracked features."""
        cfg, t = self.config, self.tracks
        pos = {int(i): k for k, i in enumerate(t.ids)}
        fresh = np.array([int(i) not in pos for i in di], bool)
        for i, c in zip(di[~fresh], cur[~fresh]):
            k = pos[int(i)]
            if cfg.drift_px < float(np.linalg.norm(c - t.px[k])) < cfg.drift_max_px:
                self.corrections.append((int(i), t.px[k].copy(), c.copy()))
                t.px[k] = c
                t.quality[k] = MATCHED_QUALITY
        return fresh

    def _keep_verified(self, why: str, counts: dict) -> None:
        """Verification stage: the pairs that agree with one planar E, then at most
        ``max_pairs`` of them (the tracked ones first, the new ones spread over the view)."""
        cfg, t = self.config, self.tracks
        if not len(t):
            return
        keep = self._verify(self.desired_kp[t.ids], t.px)
        counts["dropped_geometry"] = int(np.count_nonzero(~keep))
        t = t.select(keep)
        if cfg.max_pairs and len(t) > cfg.max_pairs:
            rd = self.redetection
            keep = spread_keep(t, self.camera, cfg, rd.lost_ids, rd.recovering(why))
            counts["capped"] = int(np.count_nonzero(~keep))
            t = t.select(keep)
        self.tracks = t

    def _matches(self, counts: dict) -> Matches:
        """The frame's output from the tracks, with its status (LOST below 8 pairs, DEGRADED
        below ``wanted``)."""
        t, wanted = self.tracks, self.config.wanted
        n = len(t)
        if n < 8:
            status, reason = TrackerStatus.LOST, f"{n} verified pairs (< 8)"
        elif n < wanted:
            status, reason = TrackerStatus.DEGRADED, f"{n} verified pairs (< {wanted})"
        else:
            status, reason = TrackerStatus.OK, f"{n} verified pairs"
        md, ma = self.desired_kp[t.ids], t.px.copy()
        if self.leveller is not None and self.leveller.R_robot_mirror is not None:
            # the pairs as an upright head sees them: the controller's planar geometry holds
            R = self.leveller.R_robot_mirror
            md, ma = upright_pixels(self.camera, R, md), upright_pixels(self.camera, R, ma)
        return Matches(
            ids=t.ids.copy(),
            desired_px=md,
            current_px=ma,
            quality=t.quality,
            status=status,
            reason=reason,
            counts=counts,
        )
