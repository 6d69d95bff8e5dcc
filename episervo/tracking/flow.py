"""Pyramidal Lucas-Kanade with a forward-backward check, and the pyramid levels a frame's
motion needs. ``cfg`` is the tracker's :class:`~episervo.tracking.tracker.TrackerConfig`
(its ``lk_*``, ``fb_*`` fields); points are (N, 2) pixels."""

from __future__ import annotations

import cv2
import numpy as np

#: LK's stopping rule: 30 iterations or a step below 0.01 px
LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


def lk(
    cfg,
    src: np.ndarray,
    dst: np.ndarray,
    p0: np.ndarray,
    init: np.ndarray | None,
    levels: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LK from src to dst with a forward-backward check -> ((N, 2) float64 points, (N,) bool
    ok, (N,) forward-backward error px). init: first guesses (N, 2) or None (p0); levels:
    pyramid levels above the image (default ``lk_levels``)."""
    lv = cfg.lk_levels if levels is None else levels
    kw = dict(winSize=(cfg.lk_window, cfg.lk_window), maxLevel=lv, criteria=LK_CRITERIA)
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


def levels_for_motion(cfg, motion_px: float) -> int:
    """Pyramid levels frame to frame: the fewest whose top level's half window covers
    ``lk_motion_margin`` times the last frame's largest displacement ``motion_px`` (plus
    2 px); all ``lk_levels`` when it is unknown (inf: after a reset, a bad frame or a frame
    without tracks)."""
    need = cfg.lk_motion_margin * motion_px + 2.0
    for lv in range(cfg.lk_min_levels, cfg.lk_levels):
        if (cfg.lk_window // 2) * 2**lv >= need:
            return lv
    return cfg.lk_levels


def track_frame(cfg, prev: np.ndarray, gray: np.ndarray, p0: np.ndarray, motion_px: float):
    """Frame-to-frame LK with the levels the motion needs; the points that fail are
    tracked again with every level (a jump the last frame did not foresee). Returns what
    :func:`lk` does."""
    lv = levels_for_motion(cfg, motion_px)
    p1, ok, fb = lk(cfg, prev, gray, p0, None, lv)
    if lv < cfg.lk_levels and not ok.all():
        bad = np.flatnonzero(~ok)
        q1, qok, qfb = lk(cfg, prev, gray, p0[bad], None, cfg.lk_levels)
        p1[bad], ok[bad], fb[bad] = q1, qok, qfb
    return p1, ok, fb
