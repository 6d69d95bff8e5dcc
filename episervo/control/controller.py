"""The two-step epipolar visual servoing controller (paper Sec. IV), as a pure object.

Feed it matched pixel pairs (desired, current) and the time step; it returns a velocity command
in the robot frame and keeps an inspectable :class:`ControllerState`. No I/O, no clocks: the
caller's ``dt`` is the only notion of time, so the same object runs in a simulation, a replay
or a service.
"""

from __future__ import annotations

import math

import numpy as np

from ..biconic import (arc_lengths_px, biconic_normals, heading_from_rotation_scan,
                       summed_azimuth_difference, unit, xi_from_singular_values)
from ..camera import HyperbolicCamera
from ..checks import check_pixels, check_positive, check_same_length
from ..errors import InputError
from ..frames import rot_z
from .config import ControllerConfig
from .limits import apply_limits
from .progress import ProgressMonitor
from .types import ZERO_TWIST, ControllerState, Phase, Twist


class _Measurement:
    """Everything one frame gives the controller, computed once per step."""

    __slots__ = ("md", "ma", "ud", "ua", "xd", "xa", "n", "n_rejected", "xi", "sigma", "_l",
                 "sigma3_unit", "xi_on", "_newton", "ok")

    def __init__(self, camera: HyperbolicCamera, md: np.ndarray, ma: np.ndarray, xi_on: str,
                 need_l: bool = True):
        N = len(md)
        x = camera._back_project(np.concatenate([md, ma]))     # one pass for both views
        ok = np.isfinite(x[:N, 0]) & np.isfinite(x[N:, 0])
        self.n = int(np.count_nonzero(ok))
        self.n_rejected = N - self.n
        self.ok = ok
        if self.n < N:
            x = np.concatenate([x[:N][ok], x[N:][ok]])
            md, ma = md[ok], ma[ok]
        self.md, self.ma = md, ma
        n = self.n
        u = unit(x)
        self.xd, self.xa = x[:n], x[n:]
        self.ud, self.ua = u[:n], u[n:]
        self.xi_on = xi_on
        self._newton: tuple[float, float] | None = None
        self._l = None
        if self.n < 3:
            self.xi, self.sigma, self._l, self.sigma3_unit = math.nan, np.full(3, np.nan), \
                np.full(3, np.nan), math.nan
            return
        M = self._M(self.xa if xi_on == "mirror" else self.ua)
        if need_l:
            _, self.sigma, Vt = np.linalg.svd(M, full_matrices=False)
            self._l = Vt[2]
        else:                       # the caller reads l from another matrix: values only
            self.sigma = np.linalg.svd(M, compute_uv=False)
        self.xi = xi_from_singular_values(self.sigma)
        self.sigma3_unit = float(self.sigma[2]) if xi_on == "unit" else None

    @property
    def l(self) -> np.ndarray:
        """(3,) common line: right singular vector of sigma_3 (computed on first use)."""
        if self._l is None:
            self._l = np.linalg.svd(self._M(self.xa if self.xi_on == "mirror" else self.ua),
                                    full_matrices=False)[2][2]
        return self._l

    def _M(self, a: np.ndarray) -> np.ndarray:
        return biconic_normals(self.xd if self.xi_on == "mirror" else self.ud, a)

    def sigma3_on_unit(self) -> float:
        """sigma_3 of M built on unit directions (whatever ``xi_on`` is)."""
        if self.sigma3_unit is None:
            self.sigma3_unit = float(np.linalg.svd(biconic_normals(self.ud, self.ua),
                                                   compute_uv=False)[2])
        return self.sigma3_unit

    def newton_heading(self, step: float) -> tuple[float, float]:
        """(sign of d xi / d theta, Newton step to the minimum of xi), from virtual rotations.

        Rotating the robot by +d rotates the current view by -d about the mirror axis, so
        xi(theta + d) = xi of the pairs (xd, Rz(-d) xa). The Newton step -xi'/xi'' (radians)
        estimates the heading error theta - theta_min. Computed once per frame.
        """
        if self._newton is None:
            self._newton = self._newton_heading(step)
        return self._newton

    def _newton_heading(self, step: float) -> tuple[float, float]:
        a = self.xa if self.xi_on == "mirror" else self.ua
        d = self.xd if self.xi_on == "mirror" else self.ud
        M2 = np.stack([biconic_normals(d, a @ rot_z(-step).T),
                       biconic_normals(d, a @ rot_z(step).T)])
        S2 = np.linalg.svd(M2, compute_uv=False)         # (2, 3), one batched call
        f_plus = xi_from_singular_values(S2[0])
        f_minus = xi_from_singular_values(S2[1])
        d1 = (f_plus - f_minus) / (2.0 * step)
        d2 = (f_plus - 2.0 * self.xi + f_minus) / (step * step)
        if d2 > 0 and abs(d1) / d2 < 0.35:
            return (1.0 if d1 >= 0 else -1.0), abs(d1) / d2
        # Not locally convex (noise dominates at this scale) or far from the minimum: take the
        # minimum of a local scan instead.
        h = heading_from_rotation_scan(self.ud, self.ua, 141, window=0.35)
        return (1.0 if h >= 0 else -1.0), abs(h)


def _common_rows(ids: np.ndarray, prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (a, b) with ids[a] == prev[b]; a binary search when ``prev`` is sorted
    (the usual case: trackers and the simulator hand pairs over sorted by id)."""
    if len(prev) and np.all(prev[1:] > prev[:-1]):
        pos = np.minimum(np.searchsorted(prev, ids), len(prev) - 1)
        a = np.flatnonzero(prev[pos] == ids)
        return a, pos[a]
    _, a, b = np.intersect1d(ids, prev, assume_unique=True, return_indices=True)
    return a, b


class EpipolarController:
    """Epipolar visual servoing of a holonomic robot with a central catadioptric camera.

    camera: the calibration the controller believes (it may differ from the true one).
    config: :class:`ControllerConfig` (``ControllerConfig.paper()`` for the paper's law).

    Call :meth:`step` once per frame with (N, 2) desired and current pixels of the same N
    features, and the seconds since the previous frame. Rows with NaN, or outside the mirror,
    are dropped and counted (``state.n_rejected``); wrong shapes raise InputError.
    """

    def __init__(self, camera: HyperbolicCamera, config: ControllerConfig | None = None):
        self.camera = camera
        self.config = config or ControllerConfig.default()
        self.reset()

    def reset(self) -> None:
        """Forget the run: back to the first phase, zero command."""
        cfg = self.config
        self.state = ControllerState(phase=Phase.ALIGN if cfg.initial_alignment else Phase.ROTATE,
                                     reason="starting")
        self._prev_cmd = ZERO_TWIST
        self._ids_in = None
        self._last_dtheta = 0.0
        self._prev_psi: float | None = None
        self._starved = 0.0
        self._c: np.ndarray | None = None
        self._s_start: float | None = None
        self._t_translate = 0.0             # seconds spent translating, and at the last
        self._t_reversal = -math.inf        # reversal along the baseline
        self._xi_exit = cfg.xi_exit
        self._heading_exit = cfg.heading_exit_rad
        self._final_rotations = 0
        self._reversals = 0                 # line search along the baseline: kept across
        self._gain_scale = 1.0              # re-rotations, so it resumes where it was
        self._count = 0
        self._init_phase_trackers()

    # ------------------------------------------------------------------ public
    @property
    def phase(self) -> Phase:
        return self.state.phase

    def step(self, md, ma, dt: float, ids=None) -> Twist:
        """One control step: (N, 2) desired pixels, (N, 2) current pixels, dt seconds -> Twist.

        ids: optional (N,) integer track ids. With them, the progress of s (its stall and line
        search tests) is measured on the pairs common to consecutive frames, so pairs that a
        tracker adds or drops do not look like motion.
        """
        md = check_pixels(md, "md", allow_nan=True)
        ma = check_pixels(ma, "ma", allow_nan=True)
        check_same_length(md, ma, "md", "ma")
        dt = check_positive(dt, "dt")
        if ids is not None:
            ids = np.asarray(ids)
            if ids.shape != (md.shape[0],) or ids.dtype.kind not in "iu":
                raise InputError("ids", f"({md.shape[0]},) integers",
                                 f"shape {ids.shape} dtype {ids.dtype}")
        self._ids_in = ids
        return self._step(md, ma, dt)

    # ------------------------------------------------------------------ internals
    def _init_phase_trackers(self) -> None:
        self._count = 0
        self._rot_progress = ProgressMonitor(0.5 * self.config.rotate_stall_s, 0.9)
        self._s_progress = ProgressMonitor(0.5 * self.config.translate_stall_s, 0.98)
        self._s_low = math.inf
        self._s_peak = -math.inf            # highest tracked s since translation or its turn
        self._holds = 0                     # stall verdicts passed over while s came back
        self._prev_pairs = None
        self._s_hist: list[float] = []
        self._s_jitter = 0.0
        self._rotated = 0.0
        self._guess: np.ndarray | None = None
        self._phi0 = math.nan
        self._travel = 0.0

    def _enter(self, phase: Phase, reason: str) -> None:
        self.state.phase = phase
        self.state.reason = reason
        self.state.entered_because = reason
        self.state.phase_time_s = 0.0
        self._init_phase_trackers()

    def _step(self, md: np.ndarray, ma: np.ndarray, dt: float) -> Twist:
        cfg, st = self.config, self.state
        st.time_s += dt
        st.phase_time_s += dt
        self._dt = dt
        if st.phase.terminal:
            self._prev_cmd = ZERO_TWIST
            return ZERO_TWIST
        m = _Measurement(self.camera, md, ma, cfg.xi_on,
                         need_l=not (st.phase is Phase.TRANSLATE and cfg.rotation_law == "newton"))
        st.n_pairs, st.n_rejected = m.n, m.n_rejected
        if m.n < cfg.min_pairs:
            self._starved += dt
            if self._starved >= cfg.starvation_timeout_s:
                self._enter(Phase.FAILED, f"only {m.n} usable pairs (need >= {cfg.min_pairs}) "
                                          f"for {self._starved:.2f} s")
            else:
                st.reason = f"waiting: {m.n} usable pairs < {cfg.min_pairs}; commanding zero"
            self._prev_cmd, self._last_dtheta, self._prev_psi = ZERO_TWIST, 0.0, None
            return ZERO_TWIST
        self._starved = 0.0
        st.xi, st.sigma = m.xi, m.sigma
        if st.phase in (Phase.ROTATE, Phase.DISAMBIGUATE):  # phi is only read there
            st.phi = summed_azimuth_difference(self.camera, m.md, m.ma)
        st.heading_estimate = None
        if st.phase is Phase.ALIGN:
            want = self._align(m)
        elif st.phase is Phase.ROTATE:
            want = self._rotate(m)
        elif st.phase is Phase.DISAMBIGUATE:
            want = self._disambiguate(m)
        else:
            want = self._translate(m)
        if st.phase.terminal:
            cmd = ZERO_TWIST
        else:
            cmd = apply_limits(want, self._prev_cmd, cfg.limits, dt)
            if not np.all(np.isfinite(cmd.as_array())):
                self._enter(Phase.FAILED, f"internal: non-finite command {cmd} "
                                          f"(xi={m.xi}, s={st.s})")
                cmd = ZERO_TWIST
        self._last_dtheta = cmd.omega * dt
        self._travel += cmd.speed * dt
        self._prev_cmd = cmd
        return cmd

    def _psi(self, m: _Measurement) -> float:
        """The rotation error Psi of eq. (7) for the configured law (see ControllerConfig)."""
        law = self.config.rotation_law
        if law == "xi":
            return m.xi
        if law == "sigma3":
            return m.sigma3_on_unit()
        return m.newton_heading(self.config.virtual_step_rad)[1]

    # ---- ALIGN: coarse rotation into the basin of eq. (7), from a virtual-rotation scan
    def _align(self, m: _Measurement) -> Twist:
        cfg, st = self.config, self.state
        st.l = m.l
        est = heading_from_rotation_scan(m.ud, m.ua, cfg.scan_steps)
        st.heading_estimate = est
        if abs(est) < cfg.align_tolerance_rad:
            st.sigma_s = 1.0 if est >= 0 else -1.0
            self._enter(Phase.ROTATE, f"aligned: heading estimate {math.degrees(est):.1f} deg")
            return self._rotate(m)
        st.reason = f"aligning: heading estimate {math.degrees(est):.1f} deg"
        return Twist(0.0, 0.0, -cfg.align_gain * est)

    # ---- ROTATE: eq. (7), omega = -alpha * sigma_s * Psi
    def _rotate(self, m: _Measurement) -> Twist:
        cfg, st = self.config, self.state
        st.l = m.l
        psi, prev_psi = self._psi(m), self._prev_psi
        self._prev_psi = psi
        newton = cfg.rotation_law == "newton"
        if newton:
            st.sigma_s = m.newton_heading(cfg.virtual_step_rad)[0]
            st.heading_estimate = st.sigma_s * psi
        elif prev_psi is not None and abs(self._last_dtheta) > 0.0:
            dpsi = psi - prev_psi
            if dpsi != 0.0:
                st.sigma_s = 1.0 if dpsi * self._last_dtheta > 0 else -1.0
        self._rotated += abs(self._last_dtheta)
        if self._rotated > cfg.max_rotation_rad:
            self._enter(Phase.FAILED, f"xi not decreasing: rotated "
                                      f"{math.degrees(self._rotated):.0f} deg, xi={m.xi:.3g}")
            return ZERO_TWIST
        close = m.xi < cfg.xi_enter or (newton and psi < cfg.heading_enter_rad)
        self._count = self._count + 1 if close else 0
        handover = None
        if self._count >= cfg.enter_frames:
            handover = (f"heading estimate {math.degrees(psi):.4f} deg, xi={m.xi:.3g}"
                        if newton else f"xi={m.xi:.3g} < {cfg.xi_enter:g}")
        elif self._rot_progress.update(psi, self._dt):
            if cfg.rotation_law != "newton" and m.xi > cfg.xi_floor_max:
                self._enter(Phase.FAILED, f"xi not decreasing: stuck at xi={m.xi:.3g} > "
                                          f"{cfg.xi_floor_max:g}, a local minimum (heading "
                                          f"outside the basin of eq. 7?)")
                return ZERO_TWIST
            handover = f"xi={m.xi:.3g} at its noise floor"
            self._xi_exit = max(cfg.xi_exit, 3.0 * m.xi)
            self._heading_exit = max(cfg.heading_exit_rad, 3.0 * psi)
        if handover is not None:
            if self._c is None:
                self._start_disambiguation(m, handover)
                return self._disambiguate(m)
            self._enter(Phase.TRANSLATE, handover + "; translating")
            return self._translate(m)
        st.reason = f"rotating: xi={m.xi:.3g}"
        # Before any rotation the commanded-sign laws guess sigma_s; the next frame's change of
        # Psi corrects it.
        return Twist(0.0, 0.0, -cfg.alpha * st.sigma_s * psi)

    # ---- DISAMBIGUATE: probe toward a guessed epipole, watch phi (Sec. IV)
    def _start_disambiguation(self, m: _Measurement, why: str) -> None:
        l = self._horizontal(m.l)
        # Guess from the features' motion: seen from the current position, displaced by +t from
        # the goal, features sit farther from +t than in the desired view.
        score = float(np.sum((m.ud - m.ua) @ l))
        guess = l if score >= 0 else -l
        self._enter(Phase.DISAMBIGUATE, why + "; probing the guessed epipole")
        self._guess = guess
        self._phi0 = self.state.phi

    def _disambiguate(self, m: _Measurement) -> Twist:
        cfg, st = self.config, self.state
        st.l = m.l
        if self._travel >= cfg.probe_distance:
            dphi = st.phi - self._phi0
            keep = dphi < 0
            self._c = self._guess if keep else -self._guess
            self._enter(Phase.TRANSLATE, f"epipole chosen: phi changed by {dphi:+.3g} rad, "
                                         f"{'kept' if keep else 'flipped'} the guess")
            return self._translate(m)
        st.epipole = self._guess
        st.epipole_px = self.camera.pixel_from_direction(self._guess)
        st.reason = f"probing: {self._travel * 100:.1f}/{cfg.probe_distance * 100:.1f} cm"
        g = self._guess
        return Twist(-cfg.probe_speed * g[0], -cfg.probe_speed * g[1], 0.0)

    # ---- TRANSLATE: eq. (8), v = -k * s * c_d with c_d locked on the current common line
    def _translate(self, m: _Measurement) -> Twist:
        cfg, st = self.config, self.state
        ua, l_raw = m.ua, None
        heading = None
        if cfg.rotation_law == "newton":
            # Take the residual heading error out of the current view before reading the
            # baseline and s: near the goal a residual of a few hundredths of a degree is as
            # large as the parallax and would tilt the common line (derotation, not motion).
            sign, step = m.newton_heading(cfg.virtual_step_rad)
            heading = sign * step
            st.heading_estimate = heading
            if step < cfg.align_tolerance_rad:
                ua = m.ua @ rot_z(heading).T
                _, _, Vt = np.linalg.svd(biconic_normals(m.ud, ua), full_matrices=False)
                l_raw = Vt[2]
        if l_raw is None:
            l_raw = m.l
        st.l = l_raw
        l = self._horizontal(l_raw)
        c = l if float(l @ self._c) >= 0 else -l
        self._c = c
        st.epipole = c
        st.epipole_px = self.camera.pixel_from_direction(c)
        si = arc_lengths_px(self.camera, m.ud, ua)
        st.s = float(np.sum(si))
        st.s_mean = st.s / m.n
        s_track = self._s_on_common_pairs(m, si, st.s_mean)
        if self._s_start is None:
            self._s_start = s_track
        self._s_peak = max(self._s_peak, s_track)
        self._t_translate += self._dt
        if st.s_mean < cfg.s_stop_px:
            if self._final_heading_check(heading):
                return ZERO_TWIST
            self._enter(Phase.DONE, f"s_mean={st.s_mean:.3g} px < {cfg.s_stop_px:g}")
            return ZERO_TWIST
        if self._s_progress.update(s_track, self._dt):
            if s_track < cfg.stall_fraction * self._s_start:
                if self._final_heading_check(heading):
                    return ZERO_TWIST
                self._enter(Phase.DONE, f"s_mean={st.s_mean:.3g} px at its noise floor")
            elif s_track > self._s_start and self._reversals < cfg.max_reversals:
                # farther from the goal than when translation began: the epipole chosen after
                # the probe was the wrong one (or the robot was pushed). Turn round, unless
                # - s is already well below its peak since the last turn: the robot is coming
                #   back. Its windows straddle the turn, so they look stalled. With actuation
                #   delay, turning again here would oscillate until FAILED. This is passed
                #   over at most twice per turn, so a real stall still ends;
                # - the line search has just turned.
                # Either way, give the direction fresh windows before judging progress again.
                if s_track < self._s_progress.ratio * self._s_peak and self._holds < 2:
                    self._holds += 1
                    st.reason = (f"s {s_track:.3g} px, down from {self._s_peak:.3g} since the "
                                 f"turn: keeping the direction")
                else:
                    if self._t_translate - self._t_reversal > cfg.translate_stall_s:
                        self._reversals += 1
                        self._t_reversal = self._t_translate
                        self._c = -c
                        self._s_low = s_track
                        self._s_peak, self._holds = s_track, 0
                    st.reason = (f"s grew from {self._s_start:.3g} to {s_track:.3g} px: "
                                 f"reversed along the baseline")
                self._s_progress.reset()
                return self._along_baseline(self._c)
            else:
                self._enter(Phase.FAILED, f"s not decreasing: s_mean={st.s_mean:.3g} px for "
                                          f"{cfg.translate_stall_s:g} s (tracked s "
                                          f"{s_track:.3g} px vs {self._s_start:.3g} at the "
                                          f"start of translation)")
            return ZERO_TWIST
        if cfg.recheck_heading:
            if heading is not None:
                drifted = abs(heading) > self._heading_exit
                what = (f"heading estimate {math.degrees(abs(heading)):.3f} deg > "
                        f"{math.degrees(self._heading_exit):.3f}")
            else:
                drifted = m.xi > self._xi_exit
                what = f"xi={m.xi:.3g} > {self._xi_exit:.3g}"
            self._count = self._count + 1 if drifted else 0
            if self._count >= cfg.enter_frames:
                self._enter(Phase.ROTATE, f"heading drifted: {what}")
                self.state.sigma_s = 1.0
                return ZERO_TWIST
        if cfg.line_search:
            self._s_low = min(self._s_low, s_track)
            self._s_hist.append(s_track)
            if len(self._s_hist) >= 3:
                a, b, c2 = self._s_hist[-3:]
                # second difference: removes the smooth trend, white noise of std sd gives
                # |.| of mean about 1.95 sd
                self._s_jitter = 0.9 * self._s_jitter + 0.1 * abs(a - 2 * b + c2) / 1.95
                del self._s_hist[:-3]
            if s_track > 1.1 * self._s_low + cfg.s_rise_px + 4.0 * self._s_jitter:
                self._reversals += 1
                if self._reversals > cfg.max_reversals:
                    if self._final_heading_check(heading):
                        return ZERO_TWIST
                    self._enter(Phase.DONE, f"s_mean={st.s_mean:.3g} px: at its minimum along "
                                            f"the baseline after {cfg.max_reversals} reversals")
                    return ZERO_TWIST
                self._gain_scale = max(0.25, 0.5 * self._gain_scale)
                self._t_reversal = self._t_translate
                self._c = -c
                self._s_low = s_track
                self._s_peak, self._holds = s_track, 0
                c = self._c
        st.reason = f"translating: s_mean={st.s_mean:.3g} px"
        return self._along_baseline(c)

    def _along_baseline(self, c: np.ndarray) -> Twist:
        """Eq. (8): v = -k s_mean c, c the unit epipole direction (robot frame)."""
        g = self.config.k * self._gain_scale * self.state.s_mean
        return Twist(-g * c[0], -g * c[1], 0.0)

    def _s_on_common_pairs(self, m: _Measurement, si: np.ndarray, s_mean: float) -> float:
        """s_mean followed through pair-set changes: scaled by the ratio of the summed arcs
        of the pairs present in this frame and the last (needs ids; else plain s_mean)."""
        ids = self._ids_in
        if ids is None:
            return s_mean
        if m.n_rejected:
            ids = ids[m.ok]
        prev = self._prev_pairs
        track = s_mean
        if prev is not None:
            p_ids, p_si, p_track = prev
            if len(ids) == len(p_ids) and np.array_equal(ids, p_ids):
                den = float(np.sum(p_si))         # the usual frame: the same pairs
                track = p_track * float(np.sum(si)) / den if den > 0 else s_mean
            else:
                a, b = _common_rows(ids, p_ids)
                den = float(np.sum(p_si[b]))
                if len(a) >= self.config.min_pairs and den > 0:
                    track = p_track * float(np.sum(si[a])) / den
        self._prev_pairs = (ids, si, track)
        return track

    def _final_heading_check(self, heading: float | None) -> bool:
        """At the goal the heading estimate is at its best (current and desired views alike):
        before DONE, rotate once more if it exceeds heading_done_rad (at most
        ``final_rotations`` times, so a noise floor cannot loop). True if ROTATE was entered."""
        cfg = self.config
        if heading is None or not cfg.recheck_heading or abs(heading) <= cfg.heading_done_rad \
                or self._final_rotations >= cfg.final_rotations:
            return False
        self._final_rotations += 1
        self._enter(Phase.ROTATE, f"final heading check: estimate "
                                  f"{math.degrees(heading):+.4f} deg")
        self.state.sigma_s = 1.0
        return True

    @staticmethod
    def _horizontal(l: np.ndarray) -> np.ndarray:
        """The common line projected on the floor plane, unit (planar motion: l_z ~ 0)."""
        x, y = float(l[0]), float(l[1])
        n = math.hypot(x, y)
        return np.array([x / n, y / n, 0.0]) if n > 0 else np.array([1.0, 0.0, 0.0])
