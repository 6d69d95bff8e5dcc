"""The image annotations of one tracker frame (``camera/annotations``): desired (red) and
current (green) features with a line between each pair, the bi-conics (blue) of up to
``max_conics`` pairs, and the epipoles (yellow circles, ``e+`` and ``e-``) once the views
differ by a translation.

Pixel coordinates: episervo puts pixel centres on integers (OpenCV); Foxglove puts the
top-left corner of the top-left pixel at (0, 0), so every annotation is shifted by half a
pixel."""

from __future__ import annotations

import numpy as np
from foxglove import messages as fg

from ..biconic import auto_epipolar, biconic_polyline, epipole_pixels
from ..control.types import Phase
from ..messages import MatchesMsg
from .primitives import BLUE, GREEN, GREY, RED, YELLOW, stamp

#: phases in which the views differ by a translation, so the epipoles mean something
ALIGNED_PHASES = (Phase.TRANSLATE.value, Phase.DONE.value)


def _points(px: np.ndarray) -> list:
    """(N, 2) episervo pixels -> Foxglove points (half a pixel shifted, see the module doc)."""
    return [fg.Point2(x=float(u) + 0.5, y=float(v) + 0.5) for u, v in px]


def _stroke(ts, kind, px: np.ndarray, color, thickness: float, fill: bool = False):
    """A points annotation of (N, 2) episervo pixels: points, lines or a line strip."""
    return fg.PointsAnnotation(
        timestamp=ts,
        type=kind,
        points=_points(px),
        outline_color=color,
        fill_color=color if fill else None,
        thickness=thickness,
    )


def _finite_runs(poly: np.ndarray) -> list[np.ndarray]:
    """The pieces of a (K, 2) polyline between its NaN rows, each at least 2 points."""
    ok = np.isfinite(poly).all(axis=1)
    runs, start = [], None
    for i, good in enumerate(np.append(ok, False)):
        if good and start is None:
            start = i
        elif not good and start is not None:
            if i - start >= 2:
                runs.append(poly[start:i])
            start = None
    return runs


def image_annotations(camera, m: MatchesMsg, phase: str, max_conics: int) -> fg.ImageAnnotations:
    """The annotations of tracker frame ``m``, stamped as it is. camera: the calibrated
    camera (None before the calibration: the features alone); phase: the controller's
    latest (the epipoles only in :data:`ALIGNED_PHASES`)."""
    ts = stamp(m.stamp)
    pts = _feature_strokes(ts, m)
    circles: list = []
    texts: list = []
    if camera is not None and len(m.ids) >= 2:
        ud = camera.back_project(m.desired_px)
        ua = camera.back_project(m.current_px)
        ok = np.isfinite(ud).all(axis=1) & np.isfinite(ua).all(axis=1)  # outside the rim
        ud, ua, ids = ud[ok], ua[ok], m.ids[ok]
        pts += _conic_strokes(ts, camera, ud, ua, ids, max_conics)
        if phase in ALIGNED_PHASES and len(ids) >= 3:
            circles, texts = _epipole_marks(ts, camera, ud, ua)
    return fg.ImageAnnotations(points=pts, circles=circles, texts=texts)


def _feature_strokes(ts, m: MatchesMsg) -> list:
    """The pair lines (grey), then the desired (red) and current (green) features."""
    pts = []
    if len(m.ids):
        pairs = np.stack([m.desired_px, m.current_px], 1).reshape(-1, 2)
        pts.append(_stroke(ts, fg.PointsAnnotationType.LineList, pairs, GREY, 1.0))
        for px, color in ((m.desired_px, RED), (m.current_px, GREEN)):
            pts.append(_stroke(ts, fg.PointsAnnotationType.Points, px, color, 4.0, fill=True))
    return pts


def _conic_strokes(ts, camera, ud, ua, ids, max_conics: int) -> list:
    """The bi-conics of up to ``max_conics`` pairs, evenly chosen by track id: (N, 3) unit
    rays ``ud`` (desired) and ``ua`` (current), their (N,) ids."""
    pts = []
    order = np.argsort(ids)
    n = min(max_conics, len(order))
    pick = order[np.linspace(0, len(order) - 1, n).astype(int)]
    for i in pick:
        if np.linalg.norm(np.cross(ud[i], ua[i])) < 1e-9:
            continue  # the pair already matches: no plane, no conic
        for run in _finite_runs(biconic_polyline(camera, ud[i], ua[i], 121)):
            pts.append(_stroke(ts, fg.PointsAnnotationType.LineStrip, run, BLUE, 1.0))
    return pts


def _epipole_marks(ts, camera, ud, ua) -> tuple[list, list]:
    """The epipoles of the auto-epipolar line of rays ``ud``, ``ua``: (circles, texts)."""
    circles, texts = [], []
    ae = auto_epipolar(ud, ua)
    for k, (u, v) in enumerate(epipole_pixels(camera, ae.l)):
        if not (np.isfinite(u) and np.isfinite(v)):
            continue
        cu, cv = float(u) + 0.5, float(v) + 0.5
        circles.append(
            fg.CircleAnnotation(
                timestamp=ts,
                position=fg.Point2(x=cu, y=cv),
                diameter=18.0,
                thickness=3.0,
                outline_color=YELLOW,
            )
        )
        texts.append(
            fg.TextAnnotation(
                timestamp=ts,
                position=fg.Point2(x=cu + 12, y=cv - 12),
                text="e+" if k == 0 else "e-",
                font_size=14.0,
                text_color=YELLOW,
            )
        )
    return circles, texts
