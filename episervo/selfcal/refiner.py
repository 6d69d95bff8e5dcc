"""The online refiner: what the controller feeds each frame, and the camera it should use.

:class:`CameraRefiner` collects the current pixels of the frames taken while the robot turns
in place (the phases ``turning``, no translation commanded for ``settle_frames`` frames),
one track per feature and turn, and fits the image centre and aspect from them every
``fit_every_frames`` frames (:func:`~episervo.selfcal.rotation_centre.fit_rotation_centre`).
Once the centre is known, the pairs of a frame before translation (their views related by
a planar motion, whatever the heading) give the mirror's shape
(:func:`~episervo.selfcal.radial.fit_radial_shape`): the heading scan of ALIGN reads it.
A refinement is proposed only if its residual (the ellipse residual for the centre, the
epipolar one for the shape) is lower than the current camera's by ``min_residual_drop`` and
it is sure enough (the sigma thresholds);
:attr:`CameraRefiner.summary` says what it estimated and why it applied it or not.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..camera.model import Camera
from .config import SelfCalConfig
from .radial import ShapeFit, fit_radial_shape, shape_name, shape_of, with_shape
from .rotation_centre import CentreFit, ellipse_residual_px, fit_rotation_centre

SHAPE_ATTEMPTS = 3
#: a centre fit closer than this to the camera's changes nothing (px, and aspect)
MIN_CHANGE_PX = 0.02
MIN_CHANGE_ASPECT = 2e-5
#: a shape fit closer than this fraction to the camera's changes nothing
MIN_CHANGE_SHAPE = 1e-5


@dataclass(kw_only=True)
class RefinerSummary:
    """What the refiner estimated, how sure it is, and what it did with it.

    centre: the centre fit the camera in use stands on (the last one applied or confirmed;
    None before one), centre_used_note its note; centre_tried: the last fit made, whatever
    became of it (centre_note says what); centre_prior_rms_px: the ellipse
    residual of the camera in use when it was judged, px; centre_applied: how many centre
    fits changed the camera; centre_settled: the camera's centre is known (applied, or
    confirmed within ``change_sigmas``). shape: the shape fit, or None; shape_applied: it
    changed the camera. centre_note, shape_note: why (text for people). cx, cy, aspect,
    shape_name, shape_value: the camera in use (:meth:`in_use`).
    """

    centre: CentreFit | None = None
    centre_used_note: str = ""
    centre_tried: CentreFit | None = None
    centre_prior_rms_px: float = math.nan
    centre_applied: int = 0
    centre_settled: bool = False
    centre_note: str = "no rotation in place yet"
    shape: ShapeFit | None = None
    shape_applied: bool = False
    shape_note: str = "waiting for the centre"
    cx: float = math.nan
    cy: float = math.nan
    aspect: float = math.nan
    shape_name: str = ""
    shape_value: float = math.nan

    @property
    def applied(self) -> bool:
        return self.centre_applied > 0 or self.shape_applied

    def in_use(self, camera: Camera) -> None:
        """Note ``camera`` as the one in use: cx, cy (px), aspect (fx / fy), shape_name
        and shape_value (b/a or xi)."""
        self.cx, self.cy, self.aspect = camera.cx, camera.cy, camera.fx / camera.fy
        self.shape_name, self.shape_value = shape_name(camera), float(shape_of(camera))

    def wire_fields(self) -> dict:
        """The ``selfcal_*`` fields of ControllerStateMsg: the camera in use (centre px,
        aspect, shape), the 1-sigma of the fits it came from (None before a fit) and how
        many refinements were applied."""
        c, sh = self.centre, self.shape
        return {
            "selfcal_cx": self.cx,
            "selfcal_cy": self.cy,
            "selfcal_aspect": self.aspect,
            "selfcal_centre_sigma_px": (
                max(c.sigma_cx, c.sigma_cy) if c is not None and c.ok else None
            ),
            "selfcal_shape": self.shape_value,
            "selfcal_shape_sigma": sh.sigma if sh is not None and sh.ok else None,
            "selfcal_applied": self.centre_applied + int(self.shape_applied),
        }


def selfcal_metrics(fields: dict, notes: dict | None = None) -> dict:
    """metrics.json's ``selfcal`` entry from the ``selfcal_*`` fields of a controller state
    (:meth:`RefinerSummary.wire_fields`, or a ControllerStateMsg's): the same names without
    the prefix, plus ``notes`` (what the refiner did and why, where known)."""
    out = {k.removeprefix("selfcal_"): v for k, v in fields.items() if k.startswith("selfcal_")}
    return {**out, **(notes or {})}


def with_centre(camera: Camera, cx: float, cy: float, aspect: float) -> Camera:
    """``camera`` with centre (cx, cy), px, and fx / fy = aspect at its mean focal length."""
    f = camera.f_mean
    return camera.with_changes(
        cx=cx, cy=cy, fx=2.0 * f * aspect / (1.0 + aspect), fy=2.0 * f / (1.0 + aspect)
    )


class CameraRefiner:
    """Refines ``camera`` from the frames :meth:`observe` is given (see the module).

    camera: the calibration believed at the start; :attr:`camera` is the one in use.
    turning: the names of the phases in which the robot turns in place (the controller's
    ALIGN and ROTATE); shaping: those in which the shape may change (before translation,
    whose estimator and law hold what they measured). The controller names them: its phase
    vocabulary sits above this layer.
    """

    def __init__(
        self,
        camera: Camera,
        config: SelfCalConfig,
        *,
        turning: frozenset[str],
        shaping: frozenset[str],
    ):
        self.camera = camera
        self.config = config
        self.turning, self.shaping = turning, shaping
        self.summary = RefinerSummary()
        self.summary.in_use(camera)
        # the robot stands still before its first command
        self._speeds: deque[float] = deque([0.0] * config.settle_frames, config.settle_frames)
        self._segment = 0
        self._in_segment = False
        self._keys: list[np.ndarray] = []
        self._px: list[np.ndarray] = []
        self._n = 0
        self._since_fit = 0
        self._shape_tries = 0
        self._shape_for = -1  # the centre_applied count the last shape fit was made for
        self._shape_wait = 0

    def observe(self, *, phase: str, ids, md: np.ndarray, ma: np.ndarray, speed: float):
        """One frame: phase (the name of the phase that handles it), ids ((N,) integer track
        ids, or None: nothing is collected), md, ma ((N, 2) desired and current pixels, NaN
        rows allowed), speed: the translation speed commanded over the interval that just
        ended, m/s. Returns the refined camera to use from this frame on, or None."""
        cfg = self.config
        self._speeds.append(float(speed))
        turning = phase in self.turning and max(self._speeds) == 0.0
        if turning and ids is not None:
            self._collect(np.asarray(ids, dtype=np.int64), ma)
            self._since_fit += 1
            if self._since_fit >= cfg.fit_every_frames:
                self._since_fit = 0
                new = self._centre_step()
                if new is not None:
                    return new
            return self._shape_due(phase, md, ma)
        if self._in_segment:  # a turn ended: its tracks are closed
            self._segment += 1
            self._in_segment = False
        return self._shape_due(phase, md, ma)

    # ------------------------------------------------------------------ the centre
    def _collect(self, ids: np.ndarray, ma: np.ndarray) -> None:
        if self._n + len(ids) > self.config.max_points:
            return
        self._in_segment = True
        self._keys.append((self._segment << 32) | ids)
        self._px.append(np.array(ma, dtype=np.float64))
        self._n += len(ids)

    def _centre_step(self) -> Camera | None:
        cfg, cam, s = self.config, self.camera, self.summary
        keys, px = np.concatenate(self._keys), np.concatenate(self._px)
        asp0 = cam.fx / cam.fy
        fit = fit_rotation_centre(
            keys,
            px,
            prior=(cam.cx, cam.cy, asp0),
            min_points=cfg.min_track_points,
            min_tracks=cfg.min_tracks,
            huber_px=cfg.huber_px,
        )
        s.centre_tried = fit
        if not fit.ok:
            s.centre_note = f"not fitted: {fit.reason}"
            return None
        if not fit.arc_deg >= cfg.min_arc_deg:
            s.centre_note = (
                f"not applied: the tracks swept {fit.arc_deg:.1f} deg (need >= {cfg.min_arc_deg:g})"
            )
            return None
        if not (
            max(fit.sigma_cx, fit.sigma_cy) <= cfg.max_sigma_centre_px
            and fit.sigma_aspect <= cfg.max_sigma_aspect
        ):
            s.centre_note = (
                f"not applied: not sure enough (1-sigma {fit.sigma_cx:.2f}, "
                f"{fit.sigma_cy:.2f} px, aspect {fit.sigma_aspect:.1e})"
            )
            return None
        prior = ellipse_residual_px(
            keys, px, cx=cam.cx, cy=cam.cy, aspect=asp0, min_points=cfg.min_track_points
        )
        s.centre_prior_rms_px = prior
        dev = max(
            abs(fit.cx - cam.cx) / max(fit.sigma_cx, MIN_CHANGE_PX),
            abs(fit.cy - cam.cy) / max(fit.sigma_cy, MIN_CHANGE_PX),
            abs(fit.aspect - asp0) / max(fit.sigma_aspect, MIN_CHANGE_ASPECT),
        )
        if dev <= cfg.change_sigmas:
            s.centre_settled = True
            s.centre_note = f"kept: the camera agrees within {dev:.1f} sigma"
            s.centre, s.centre_used_note = fit, s.centre_note
            return None
        if not fit.rms_px < (1.0 - cfg.min_residual_drop) * prior:
            s.centre_note = (
                f"not applied: residual {fit.rms_px:.3f} px, not below {prior:.3f} px "
                f"by {100 * cfg.min_residual_drop:g} %"
            )
            return None
        self.camera = with_centre(cam, fit.cx, fit.cy, fit.aspect)
        s.in_use(self.camera)
        s.centre_applied += 1
        s.centre_settled = True
        s.centre_note = (
            f"applied: centre ({fit.cx:.2f}, {fit.cy:.2f}) px +- ({fit.sigma_cx:.2f}, "
            f"{fit.sigma_cy:.2f}), aspect {fit.aspect:.5f} +- {fit.sigma_aspect:.1e}; "
            f"ellipse residual {prior:.3f} -> {fit.rms_px:.3f} px"
        )
        s.centre, s.centre_used_note = fit, s.centre_note
        return self.camera

    # ------------------------------------------------------------------ the shape
    def _shape_due(self, phase: str, md: np.ndarray, ma: np.ndarray) -> Camera | None:
        """The shape is fitted once the centre is settled (the pairs of any frame before
        translation: their views are related by a planar motion, the heading need not be
        known), again after each centre change, at most SHAPE_ATTEMPTS times, every
        ``fit_every_frames`` frames."""
        s = self.summary
        if not (self.config.shape and s.centre_settled and not s.shape_applied):
            return None
        if phase not in self.shaping or self._shape_tries >= SHAPE_ATTEMPTS:
            return None
        if self._shape_for == s.centre_applied and self._shape_wait > 0:
            self._shape_wait -= 1
            return None
        self._shape_for = s.centre_applied
        self._shape_wait = self.config.fit_every_frames
        self._shape_tries += 1
        return self._shape_step(md, ma)

    def _shape_step(self, md: np.ndarray, ma: np.ndarray) -> Camera | None:
        cfg, s = self.config, self.summary
        if not s.centre_settled:
            s.shape_note = "not fitted: the image centre is not known (no turn fitted)"
            return None
        fit = fit_radial_shape(self.camera, [(md, ma)])
        s.shape = fit
        if not fit.ok:
            s.shape_note = f"not fitted: {fit.reason}"
            return None
        if not fit.sigma <= cfg.max_rel_sigma_shape * abs(fit.value):
            s.shape_note = f"not applied: {fit.name} = {fit.value:.4f} +- {fit.sigma:.4f}"
            return None
        dev = abs(fit.value - fit.prior) / max(fit.sigma, MIN_CHANGE_SHAPE * abs(fit.prior))
        if dev <= cfg.change_sigmas:
            s.shape_note = f"kept: the camera's {fit.name} agrees within {dev:.1f} sigma"
            return None
        if not fit.residual < (1.0 - cfg.min_residual_drop) * fit.residual_prior:
            s.shape_note = (
                f"not applied: epipolar residual {fit.residual:.2e}, not below "
                f"{fit.residual_prior:.2e} by {100 * cfg.min_residual_drop:g} %"
            )
            return None
        self.camera = with_shape(self.camera, fit.value)
        s.in_use(self.camera)
        s.shape_applied = True
        s.shape_note = (
            f"applied: {fit.name} {fit.prior:.4f} -> {fit.value:.4f} +- {fit.sigma:.4f}; "
            f"epipolar residual {fit.residual_prior:.2e} -> {fit.residual:.2e}"
        )
        return self.camera


__all__ = ["CameraRefiner", "RefinerSummary", "selfcal_metrics", "with_centre"]
