"""TRANSLATE: along the baseline given by the epipoles (eq. 8 or the signed law) to the goal.

Each frame: take the residual heading out of the current view (radian laws), read the common
line and keep the epipole's sign continuous, measure s (summed bi-conic arcs, eq. 8's s(t))
and the arrival estimate (noise floor, signed distance), re-check the heading, then let the
translation law decide. The law only *proposes* arrival; :func:`arrival_test` decides DONE.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...biconic import arc_lengths_px, biconic_normals, common_line, rotate_about_axis
from ..arrival import ArrivalEstimate, ArrivalEstimator, ArrivalVerdict, arrival_test
from ..laws import rotation_law, translation_law
from ..laws.base import TranslationStep
from ..types import Phase, Twist
from ..transitions import (
    ARRIVED,
    DIVERGING,
    FINAL_HEADING_CHECK,
    HEADING_DRIFTED,
    HEADING_KEEPS_DRIFTING,
    STOPPED_SHORT,
)
from .base import Outcome, PhaseHandler, horizontal


@dataclass(kw_only=True)
class TranslationView:
    """What the translation law reads of one frame. c: (3,) epipole in use, robot frame.
    s_mean: s / n, px; s_track: s_mean followed through pair-set changes; arrival: the
    frame's :class:`ArrivalEstimate`; heading: the planar fit's heading estimate (the
    derotation plus its residual), radians, or None."""

    c: np.ndarray
    s_mean: float
    s_track: float
    arrival: ArrivalEstimate
    heading: float | None
    #: what the arrival test should judge, if the law averaged it: (ArrivalEstimate, heading
    #: radians), and the law's own verdict on them if it ran the test
    verdict_inputs: tuple[ArrivalEstimate, float | None] | None = None
    verdict: ArrivalVerdict | None = None


class Translate(PhaseHandler):
    phase = Phase.TRANSLATE

    def needs_common_line(self) -> bool:
        # a radian law derotates the view and reads l from that matrix instead
        return not rotation_law(self.config.rotation_law).radians

    def virtual_step(self) -> float | None:
        # a radian law reads the virtual rotations first (_derotate)
        return None if self.needs_common_line() else self.config.virtual_step_rad

    def enter(self, ctx, m) -> None:
        run = ctx.run
        self.count = 0
        self.tracked = TrackedS(self.config.min_pairs)
        self.law = translation_law(self.config.translation_law)(self.config, run.carry)
        if run.arrival is None:
            cfg = self.config
            run.arrival = ArrivalEstimator(
                ctx.camera,
                cfg.kappa_prior,
                cfg.kappa_window_frames,
                cfg.kappa_min_travel_m,
                (cfg.kappa_min, cfg.kappa_max),
            )
            run.carry["c_ref"] = run.c.copy()
            run.carry["displacement"] = 0.0

    def step(self, ctx, m) -> Outcome:
        """One frame, in named steps: derotate the view, measure it (epipole, arrival
        estimate, s), re-check the heading, let the law decide, then turn its proposal
        into a command or a verdict."""
        rot = self._derotate(ctx, m)
        view = self._measure(ctx, m, rot)
        drifted = self._recheck_heading(ctx, m, rot.heading)
        if drifted is not None:
            return drifted
        out = self.law.step(ctx, m, view)
        st, run = ctx.state, ctx.run
        st.epipole = run.c
        st.epipole_px = ctx.camera.pixel_from_direction(run.c)
        if out.verdict is None:
            st.reason = out.reason
            return Outcome(_robot_twist(out, rot.derotated))
        if out.verdict == "diverging":
            return Outcome(Twist(), DIVERGING, out.reason)
        return self._judge(ctx, out, view)

    def _derotate(self, ctx, m) -> _Derotation:
        """Radian laws: take the residual heading error out of the current view before reading
        the baseline and s (near the goal a residual of a few hundredths of a degree is as
        large as the parallax and would tilt the common line: derotation, not motion)."""
        cfg, st = self.config, ctx.state
        ua, l_raw, heading, derotated = m.ua, None, None, 0.0
        if ctx.rotation.radians:
            sign, step = m.newton_heading(cfg.virtual_step_rad)
            heading = sign * step
            st.heading_estimate = heading
            if step < cfg.align_tolerance_rad:
                derotated = heading
                ua = rotate_about_axis(m.ua, heading)
                l_raw = common_line(biconic_normals(m.ud, ua))
        if l_raw is None:
            l_raw = m.l
        return _Derotation(ua, l_raw, heading, derotated)

    def _measure(self, ctx, m, rot: _Derotation) -> TranslationView:
        """The epipole (its sign kept continuous), the arrival estimate, s and the tracked s."""
        st, run = ctx.state, ctx.run
        st.l = rot.l_raw
        l = horizontal(rot.l_raw)
        c = l if float(l @ run.c) >= 0 else -l
        run.c = c
        carry = run.carry
        c_ref = carry["c_ref"]
        p = ctx.prev_cmd
        carry["displacement"] += (p.vx * c_ref[0] + p.vy * c_ref[1]) * ctx.dt
        ua = rot.ua
        est = run.arrival.update(
            m.ud, ua, m.md, c, carry["displacement"], 1.0 if float(c @ c_ref) >= 0 else -1.0
        )
        st.arrival = est
        if rot.derotated and math.isfinite(est.dheading_rad):
            # s on the view derotated by the planar fit's finer heading: near the goal the
            # virtual-rotation estimate wanders by tenths of a degree under noise, which alone
            # moves a feature at the horizon by pixels
            ua = rotate_about_axis(ua, est.dheading_rad)
        si = arc_lengths_px(ctx.camera, m.ud, ua)
        st.s = float(np.add.reduce(si))
        st.s_mean = st.s / m.n
        s_track = self.tracked.update(ctx.ids, m, si, st.s_mean, st.s)
        # the heading as the planar fit sees it: what the view was derotated by, plus its residual
        finite = math.isfinite(est.dheading_rad)
        fine = rot.derotated + est.dheading_rad if finite else rot.heading
        return TranslationView(c=c, s_mean=st.s_mean, s_track=s_track, arrival=est, heading=fine)

    def _recheck_heading(self, ctx, m, heading: float | None) -> Outcome | None:
        """Back to ROTATE if the heading drifted beyond its exit threshold on enter_frames
        frames (FAILED once max_drift_rotations re-rotations are spent); None otherwise."""
        cfg, st, run = self.config, ctx.state, ctx.run
        if not cfg.recheck_heading:
            return None
        drifted = abs(heading) > run.heading_exit if heading is not None else m.xi > run.xi_exit
        self.count = self.count + 1 if drifted else 0
        if self.count < cfg.enter_frames:
            return None
        if heading is not None:
            what = (
                f"heading estimate {math.degrees(abs(heading)):.3f} deg > "
                f"{math.degrees(run.heading_exit):.3f}"
            )
        else:
            what = f"xi={m.xi:.3g} > {run.xi_exit:.3g}"
        if run.drift_rotations >= cfg.max_drift_rotations:
            return Outcome(
                Twist(),
                HEADING_KEEPS_DRIFTING,
                f"heading keeps drifting: {what} after {run.drift_rotations} re-rotations",
            )
        run.drift_rotations += 1
        st.sigma_s = 1.0
        return Outcome(Twist(), HEADING_DRIFTED, f"heading drifted: {what}")

    def _judge(self, ctx, out: TranslationStep, view: TranslationView) -> Outcome:
        """The law proposed arrival or stalled: the arrival test decides DONE, a final heading
        check, or STALLED (on the law's average of the estimate, if it kept one)."""
        cfg, st, run = self.config, ctx.state, ctx.run
        est, heading = view.arrival, view.heading
        if view.verdict_inputs is not None:
            est, heading = view.verdict_inputs
            st.arrival = est
        st.heading_estimate = heading
        verdict = (
            view.verdict if view.verdict is not None else arrival_test(est, st.s_mean, heading, cfg)
        )
        if verdict.ok:
            return Outcome(Twist(), ARRIVED, f"{out.reason}; {verdict.reason}")
        recheck = cfg.recheck_heading and run.final_rotations < cfg.final_rotations
        if verdict.position_ok and recheck:
            run.final_rotations += 1
            st.sigma_s = 1.0
            return Outcome(
                Twist(),
                FINAL_HEADING_CHECK,
                f"final heading check: estimate {math.degrees(heading or 0.0):+.4f} deg",
            )
        return Outcome(
            Twist(),
            STOPPED_SHORT,
            f"stopped short of the goal ({out.reason}): {verdict.reason}; residual "
            f"s_mean {st.s_mean:.3g} px, distance estimate "
            f"{abs(est.distance_m) * 100:.1f} +/- {est.distance_se_m * 100:.1f} cm",
        )


@dataclass(frozen=True)
class _Derotation:
    """The current view as TRANSLATE reads it. ua: (n, 3) current directions, derotated by
    ``derotated`` radians (0: as measured); l_raw: (3,) the common line of that view;
    heading: the virtual rotations' heading estimate, radians (None for laws not in
    radians)."""

    ua: np.ndarray
    l_raw: np.ndarray
    heading: float | None
    derotated: float


def _robot_twist(out: TranslationStep, derotated: float) -> Twist:
    """The law read the derotated view (the goal's axes): its velocity back in the robot
    frame."""
    v = out.velocity
    if not derotated:
        return Twist(float(v[0]), float(v[1]), out.omega)
    cs, sn = math.cos(derotated), math.sin(derotated)
    return Twist(float(cs * v[0] + sn * v[1]), float(-sn * v[0] + cs * v[1]), out.omega)


class TrackedS:
    """s_mean followed through pair-set changes: scaled by the ratio of the summed arcs of the
    pairs present in this frame and the last (needs track ids; else plain s_mean), so pairs a
    tracker adds or drops do not look like motion."""

    def __init__(self, min_pairs: int):
        self.min_pairs = min_pairs
        self.prev: tuple[np.ndarray, np.ndarray, float, float] | None = None

    def update(
        self, ids: np.ndarray | None, m, si: np.ndarray, s_mean: float, s: float | None = None
    ) -> float:
        """The tracked s_mean of this frame: ids (N,) the track ids of the frame's pairs (or
        None), si (n,) the arcs of its usable pairs, px, s_mean their mean and s their sum
        (``float(np.sum(si))``, if the caller has it)."""
        if ids is None:
            return s_mean
        if m.n_rejected:
            ids = ids[m.ok]
        if s is None:
            s = float(np.add.reduce(si))
        track = s_mean
        if self.prev is not None:
            p_ids, p_si, p_track, p_s = self.prev
            if len(ids) == len(p_ids) and _same_ids(ids, p_ids):
                den = p_s  # the usual frame: the same pairs
                track = p_track * s / den if den > 0 else s_mean
            else:
                a, b = common_rows(ids, p_ids)
                den = float(np.sum(p_si[b]))
                if len(a) >= self.min_pairs and den > 0:
                    track = p_track * float(np.sum(si[a])) / den
        self.prev = (ids, si, track, s)
        return track


def _same_ids(ids: np.ndarray, prev: np.ndarray) -> bool:
    """Whether two (n,) integer id arrays of one length hold the same ids in the same order
    (of one dtype, integers are equal exactly when their bytes are)."""
    if ids.dtype == prev.dtype:
        return ids.tobytes() == prev.tobytes()
    return bool((ids == prev).all())


def common_rows(ids: np.ndarray, prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (a, b) with ids[a] == prev[b]; a binary search when ``prev`` is sorted
    (the usual case: trackers and the simulator hand pairs over sorted by id)."""
    if len(prev) and np.all(prev[1:] > prev[:-1]):
        pos = np.minimum(np.searchsorted(prev, ids), len(prev) - 1)
        a = np.flatnonzero(prev[pos] == ids)
        return a, pos[a]
    _, a, b = np.intersect1d(ids, prev, assume_unique=True, return_indices=True)
    return a, b
