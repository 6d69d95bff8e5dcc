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
import enum
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..camera import Camera
from ..epipolar import ransac_essential
from ..errors import ConfigError
from ..params import check_fields, param


REDETECTION_COUNTS = (
    "rematch_few_pairs",
    "rematch_tracks_lost",
    "rematch_refresh",
    "drift_corrected",
)


class TrackerStatus(str, enum.Enum):
    OK = "OK"
    DEGRADED = "DEGRADED"
    LOST = "LOST"


#: why a tracker parameter cannot change while it runs
_AT_START = "is read at start (and at each teach)"


def _p(default, doc, unit="", **kw):
    return param(default, doc, unit, why=_AT_START, **kw)


@dataclass(frozen=True)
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


@dataclass
class Matches:
    """One frame's output. ids (N,) int track ids; desired_px, current_px (N, 2) pixels;
    quality (N,) in (0, 1] (1 = forward-backward error 0); status and a reason."""

    ids: np.ndarray
    desired_px: np.ndarray
    current_px: np.ndarray
    quality: np.ndarray
    status: TrackerStatus
    reason: str = ""
    counts: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.ids)


def mutual_ratio_matches(
    a: np.ndarray, b: np.ndarray, ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """Descriptor pairs (i, j) where b[j] is a[i]'s nearest neighbour, nearer than ``ratio``
    times the second nearest (Lowe's test), and a[i] is b[j]'s nearest too (mutual best).

    a: (N, D), b: (M, D) float32 descriptors, M >= 2. Returns ((K,) indexes into a, (K,)
    into b), in a's order. All squared L2 distances come from one matrix product (both
    directions share it): about a sixth of the time of OpenCV's brute-force matcher run
    once each way, and the same pairs up to float32 rounding of near ties. b's nearest a
    is read with an argmin down only the columns some a reaches at their least distance (an
    argmin down every column of a row-major matrix costs twenty times a min): the same
    answer, the first of exactly equal a included."""
    a = np.asarray(a, np.float32)
    b = np.asarray(b, np.float32)
    d = a @ b.T
    d *= -2.0
    d += np.einsum("ij,ij->i", a, a)[:, None]
    d += np.einsum("ij,ij->i", b, b)[None, :]
    rows = np.arange(len(a))
    j1 = np.argmin(d, axis=1)
    d1 = d[rows, j1]  # a copy (fancy indexing)
    # a[i] can be b[j1]'s nearest only at that column's least distance; of those columns,
    # the argmin down each (the first a of equals) decides
    reach = d1 <= d.min(axis=0)[j1]
    cols = np.unique(j1[reach])
    back = np.full(len(b), -1)
    back[cols] = np.argmin(d[:, cols], axis=0)
    d[rows, j1] = np.inf
    d2 = d.min(axis=1)
    ok = (np.maximum(d1, 0.0) < (ratio * ratio) * d2) & (back[j1] == rows)
    return rows[ok], j1[ok]


def spread_pick(bins: np.ndarray, taken: np.ndarray, room: int) -> np.ndarray:
    """Indexes of at most ``room`` candidates, filling the emptiest sectors first.

    bins: (N,) int sector of each candidate; taken: (S,) int pairs each sector already
    holds. A candidate's level is its rank among its sector's candidates (in their order)
    plus the sector's taken count; the lowest levels win, ties in candidate order (water
    filling: the sectors end as even as the candidates allow)."""
    order = np.lexsort((np.arange(len(bins)), bins))
    sb = bins[order]
    first = np.searchsorted(sb, sb)  # each one's sector's first place in the sorted order
    level = np.empty(len(bins), np.int64)
    level[order] = np.arange(len(bins)) - first + taken[sb]
    return np.sort(np.argsort(level, kind="stable")[:room])


def _empty(status: TrackerStatus, reason: str) -> Matches:
    z = np.zeros((0, 2))
    return Matches(np.zeros(0, np.int64), z, z.copy(), np.zeros(0), status, reason)


class PanoramicTracker:
    """Tracks the desired image's features through a stream of current images.

    camera: calibration (for the mirror mask and the geometric verification).
    desired: the target image, (H, W) uint8 mono or (H, W, 3) BGR, of the camera's size.
    match_threads: OpenCV threads for a SIFT detection (0: the process's setting). The
    detection is the one long step, while which the other nodes of a lockstep pipeline wait:
    two threads halve it where every other frame runs on one; the features are the same.
    """

    def __init__(
        self,
        camera: Camera,
        desired: np.ndarray,
        config: TrackerConfig | None = None,
        seed: int = 0,
        match_threads: int = 0,
    ):
        if match_threads < 0:
            raise ConfigError(f"match_threads must be >= 0 (0: the process's), got {match_threads}")
        self.match_threads = match_threads
        self.camera = camera
        self.config = config or TrackerConfig()
        self._rng = np.random.default_rng(seed)
        self.mask = self._ring_mask()
        gray, why = self._to_gray(desired)
        if gray is None:
            raise ConfigError(f"desired image: {why}")
        self.desired = gray
        self._sift = cv2.SIFT_create(nfeatures=self.config.max_features)
        self._sift_initial = cv2.SIFT_create(nfeatures=self.config.initial_features)
        kp, des = self._detect(self._sift_initial, gray)
        self.desired_kp = np.array([k.pt for k in kp], np.float64).reshape(-1, 2)
        self.desired_des = des if des is not None else np.zeros((0, 128), np.float32)
        self.reset()

    def reset(self) -> None:
        self._ids = np.zeros(0, np.int64)  # index into desired_kp
        self._cur = np.zeros((0, 2))
        self._prev: np.ndarray | None = None
        self.frames = 0
        self.rematches = 0
        # re-detections by reason (rematch_few_pairs, ...) and drift_corrected, since reset
        self.totals: collections.Counter[str] = collections.Counter()
        self._recent: collections.deque[np.ndarray] = collections.deque(
            maxlen=self.config.redetect_window
        )  # pairs of the last frames
        self._matched_at = 0  # the frame of the last matching against the desired image
        self._motion_px = np.inf  # the largest track displacement of the last frame (inf: unknown)
        # after a sudden loss: the desired features it took, and the tries left
        self._lost_ids, self._lost_tries = np.zeros(0, np.int64), 0

    # ------------------------------------------------------------------ helpers
    def _ring_mask(self) -> np.ndarray:
        c = self.camera
        vv, uu = np.mgrid[0 : c.height, 0 : c.width]
        r = np.hypot((uu - c.cx) * c.f_mean / c.fx, (vv - c.cy) * c.f_mean / c.fy)
        rim = c.rim_px if np.isfinite(c.rim_px) else 0.5 * min(c.width, c.height)
        m = (r < rim - self.config.ring_margin_px) & (r > self.config.inner_radius_px)
        m &= c.mask_image() > 0  # the calibration's dead zone and hidden sectors
        return (m * 255).astype(np.uint8)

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
        xd = self.camera.back_project(md)
        xa = self.camera.back_project(ma)
        ok = np.isfinite(xd[:, 0]) & np.isfinite(xa[:, 0])
        keep = np.zeros(len(md), bool)
        if ok.sum() < 8:
            return keep
        _, inl = ransac_essential(
            xd[ok],
            xa[ok],
            threshold_rad=self.config.ransac_threshold_rad,
            iterations=self.config.ransac_iterations,
            rng=self._rng,
        )
        keep[np.flatnonzero(ok)[inl]] = True
        return keep

    def _detect(self, sift, gray: np.ndarray):
        """SIFT keypoints and descriptors inside the mask, on ``match_threads`` threads."""
        if not self.match_threads:
            return sift.detectAndCompute(gray, self.mask)
        before = cv2.getNumThreads()
        cv2.setNumThreads(self.match_threads)
        try:
            return sift.detectAndCompute(gray, self.mask)
        finally:
            cv2.setNumThreads(before)

    def _match(
        self, gray: np.ndarray, exclude: np.ndarray, initial: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Descriptor matches (desired index, current pixel) for desired features not in
        ``exclude`` (every one when it is empty): ratio test and mutual best. initial: detect
        the denser feature set."""
        kp, des = self._detect(self._sift_initial if initial else self._sift, gray)
        if des is None or len(kp) < 2 or len(self.desired_des) < 2:
            return np.zeros(0, np.int64), np.zeros((0, 2))
        di, dj = mutual_ratio_matches(self.desired_des, des, self.config.ratio)
        keep = ~np.isin(di, exclude)
        di, dj = di[keep], dj[keep]
        pts = np.array([k.pt for k in kp], np.float64).reshape(-1, 2)
        return di.astype(np.int64), pts[dj]

    def _lk(
        self,
        src: np.ndarray,
        dst: np.ndarray,
        p0: np.ndarray,
        init: np.ndarray | None,
        levels: int | None = None,
    ):
        """LK from src to dst with a forward-backward check -> (points (N, 2), ok, fb error).
        levels: pyramid levels above the image (default ``lk_levels``)."""
        cfg = self.config
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        lv = cfg.lk_levels if levels is None else levels
        kw = dict(winSize=(cfg.lk_window, cfg.lk_window), maxLevel=lv, criteria=crit)
        p0f = p0.astype(np.float32).reshape(-1, 1, 2)
        if init is not None:
            p1, st, _ = cv2.calcOpticalFlowPyrLK(
                src,
                dst,
                p0f,
                init.astype(np.float32).reshape(-1, 1, 2).copy(),
                flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                **kw,
            )
        else:
            p1, st, _ = cv2.calcOpticalFlowPyrLK(src, dst, p0f, None, **kw)
        # back from p1, starting at p0: a true track returns within fb_max_px, which the
        # finest levels find (the coarse ones only widen a search that starts at the answer)
        kw["maxLevel"] = min(lv, cfg.fb_levels)
        pb, stb, _ = cv2.calcOpticalFlowPyrLK(
            dst, src, p1, p0f.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw
        )
        fb = np.linalg.norm(pb.reshape(-1, 2) - p0, axis=1)
        ok = (st.ravel() == 1) & (stb.ravel() == 1) & (fb < cfg.fb_max_px)
        return p1.reshape(-1, 2).astype(np.float64), ok, fb

    def _levels_for_motion(self) -> int:
        """Pyramid levels frame to frame: the fewest whose top level's half window covers
        ``lk_motion_margin`` times the last frame's largest displacement (plus 2 px); all
        ``lk_levels`` when it is unknown (after a reset, a bad frame or a frame
        without tracks)."""
        cfg = self.config
        need = cfg.lk_motion_margin * self._motion_px + 2.0
        for lv in range(cfg.lk_min_levels, cfg.lk_levels):
            if (cfg.lk_window // 2) * 2**lv >= need:
                return lv
        return cfg.lk_levels

    def _track(self, prev: np.ndarray, gray: np.ndarray, p0: np.ndarray):
        """Frame-to-frame LK with the levels the motion needs; the points that fail are
        tracked again with every level (a jump the last frame did not foresee)."""
        cfg = self.config
        lv = self._levels_for_motion()
        p1, ok, fb = self._lk(prev, gray, p0, None, lv)
        if lv < cfg.lk_levels and not ok.all():
            bad = np.flatnonzero(~ok)
            q1, qok, qfb = self._lk(prev, gray, p0[bad], None, cfg.lk_levels)
            p1[bad], ok[bad], fb[bad] = q1, qok, qfb
        return p1, ok, fb

    def _spread_keep(self, added: np.ndarray, recovering: bool) -> np.ndarray:
        """(N,) bool: the pairs kept under ``max_pairs``: every tracked one, and of the
        ``added`` ones (just matched) those that fill the emptiest azimuth sectors first.
        After a sudden loss, the features it took come back first, and room stays kept for
        those still hidden (at most down to ``wanted`` pairs), so that features found
        elsewhere meanwhile do not fill the cap and shut them out. recovering: a sudden
        loss is being recovered (its last try included, when no tries are left)."""
        cfg, c = self.config, self.camera
        az = np.arctan2(self._cur[:, 1] - c.cy, self._cur[:, 0] - c.cx)
        nb = cfg.spread_bins
        b = np.minimum(((az + np.pi) * (nb / (2 * np.pi))).astype(np.int64), nb - 1)
        keep = ~added
        room = cfg.max_pairs - int(np.count_nonzero(keep))
        new = np.flatnonzero(added)
        lost = np.isin(self._ids[new], self._lost_ids) if recovering else np.zeros(len(new), bool)
        reserve = len(np.setdiff1d(self._lost_ids, self._ids[keep])) if recovering else 0

        def take(group: np.ndarray, room: int) -> int:
            if room > 0 and len(group):
                pick = group[spread_pick(b[group], np.bincount(b[keep], minlength=nb), room)]
                keep[pick] = True
                return len(pick)
            return 0

        back = take(new[lost], room)
        # the others: the room left, but what the still-hidden ones keep
        n = int(np.count_nonzero(keep))
        floor = min(cfg.wanted, cfg.max_pairs) - n
        take(new[~lost], max(room - back - max(reserve - back, 0), floor, 0))
        return keep

    def _rematch_reason(self, anchored: bool) -> str:
        """Why this frame matches against the desired image again: "few_pairs",
        "tracks_lost", "refresh", or "" for not."""
        cfg, n = self.config, len(self._ids)
        since = self.frames - self._matched_at
        if n < 8 or (n < cfg.replenish_below and since >= cfg.replenish_every):
            return "few_pairs"
        top = max(self._recent, key=len, default=np.zeros(0, np.int64))  # the most pairs
        if not self._lost_tries and n < cfg.redetect_share * len(top):
            # a sudden loss: something hides part of the view (a person walking by)
            self._lost_ids = np.setdiff1d(top, self._ids)
            self._lost_tries = cfg.redetect_tries
        elif self._lost_tries and np.isin(self._lost_ids, self._ids).mean() >= 0.5:
            # back: half the features it took are tracked again (not merely as many pairs
            # found elsewhere while the hidden part stays hidden)
            self._lost_ids, self._lost_tries = np.zeros(0, np.int64), 0
        if self._lost_tries and since >= cfg.redetect_every:
            self._lost_tries -= 1
            return "tracks_lost"
        if cfg.refresh_every and since >= cfg.refresh_every and not anchored:
            return "refresh"
        return ""

    # ------------------------------------------------------------------ the frame
    def step(self, image) -> Matches:
        """Track into a new current image; never raises for a bad frame."""
        gray, why = self._to_gray(image)
        if gray is None:
            self._motion_px = np.inf  # the next frame is two frames' motion away
            return _empty(TrackerStatus.LOST, f"bad frame: {why}")
        self.frames += 1
        self.corrections: list[tuple[int, np.ndarray, np.ndarray]] = []
        cfg = self.config
        counts = {"dropped_lk": 0, "dropped_geometry": 0, "added": 0}
        quality = np.ones(len(self._ids))
        disp = np.inf
        if not (len(self._ids) and self._prev is not None):
            self._motion_px = np.inf
        else:
            md = self.desired_kp[self._ids]
            disp = np.median(np.linalg.norm(self._cur - md, axis=1))
            if disp < cfg.anchor_px:
                # from the last positions: the motion since the last frame is small
                p1, ok, fb = self._lk(self.desired, gray, md, self._cur, cfg.anchored_levels)
                # views alike: every true pair is displaced about as little as the median;
                # a pair far beyond it is a wrong match that slipped through verification
                d = np.linalg.norm(p1 - md, axis=1)
                far = d > 3.0 * max(disp, 1.0) + 5.0
                counts["dropped_displacement"] = int(np.count_nonzero(far & ok))
                ok &= ~far
            else:
                p1, ok, fb = self._track(self._prev, gray, self._cur)
            moved = np.linalg.norm(p1[ok] - self._cur[ok], axis=1)
            self._motion_px = float(moved.max()) if len(moved) else np.inf
            counts["dropped_lk"] = int(np.count_nonzero(~ok))
            self._ids, self._cur = self._ids[ok], p1[ok]
            quality = 1.0 / (1.0 + fb[ok])
        anchored = bool(len(self._ids)) and self._prev is not None and disp < cfg.anchor_px
        why = self._rematch_reason(anchored)
        added = np.zeros(len(self._ids), bool)  # the pairs this frame's matching adds
        if why:
            counts["rematch_" + why] = 1
            refresh = why == "refresh"
            # looking for the features lost or drifted: the denser detector, as at the start
            di, cur = self._match(
                gray,
                np.zeros(0, np.int64) if refresh else self._ids,
                initial=why != "few_pairs" or len(self._ids) < 8,
            )
            if refresh and len(di):  # tracked features: correct the ones that drifted
                pos = {int(i): k for k, i in enumerate(self._ids)}
                fresh = np.array([int(i) not in pos for i in di], bool)
                for i, c in zip(di[~fresh], cur[~fresh]):
                    k = pos[int(i)]
                    if cfg.drift_px < float(np.linalg.norm(c - self._cur[k])) < cfg.drift_max_px:
                        self.corrections.append((int(i), self._cur[k].copy(), c.copy()))
                        self._cur[k] = c
                        quality[k] = 0.5
                counts["drift_corrected"] = len(self.corrections)
                di, cur = di[fresh], cur[fresh]
            self.rematches += 1
            self._matched_at = self.frames
            added = np.arange(len(self._ids) + len(di)) >= len(self._ids)
            if len(di):
                counts["added"] = len(di)
                self._ids = np.concatenate([self._ids, di])
                self._cur = np.concatenate([self._cur, cur])
                quality = np.concatenate([quality, np.full(len(di), 0.5)])
        if len(self._ids):
            keep = self._verify(self.desired_kp[self._ids], self._cur)
            counts["dropped_geometry"] = int(np.count_nonzero(~keep))
            self._ids, self._cur, quality = self._ids[keep], self._cur[keep], quality[keep]
            added = added[keep]
            if cfg.max_pairs and len(self._ids) > cfg.max_pairs:
                keep = self._spread_keep(added, why == "tracks_lost" or self._lost_tries > 0)
                counts["capped"] = int(np.count_nonzero(~keep))
                self._ids, self._cur, quality = self._ids[keep], self._cur[keep], quality[keep]
        self._recent.append(self._ids.copy())
        self.totals.update({k: v for k, v in counts.items() if k in REDETECTION_COUNTS})
        self._prev = gray
        n = len(self._ids)
        if n < 8:
            status, reason = TrackerStatus.LOST, f"{n} verified pairs (< 8)"
        elif n < cfg.wanted:
            status, reason = TrackerStatus.DEGRADED, f"{n} verified pairs (< {cfg.wanted})"
        else:
            status, reason = TrackerStatus.OK, f"{n} verified pairs"
        return Matches(
            self._ids.copy(),
            self.desired_kp[self._ids],
            self._cur.copy(),
            quality,
            status,
            reason,
            counts,
        )
