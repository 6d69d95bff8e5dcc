"""The two-step epipolar visual servoing controller (paper Sec. IV), as a phase machine.

Feed it matched pixel pairs (desired, current) and the time step; it returns a velocity command
in the robot frame and keeps an inspectable :class:`ControllerState`. No I/O, no clocks: the
caller's ``dt`` is the only notion of time, so the same object runs in a simulation, a replay
or a service. Every window and timeout counts frames or commanded motion.

Each frame: one :class:`Measurement` of the pairs; the running phase (one module each in
:mod:`episervo.control.phases`) returns the twist it wants and, where it applies, one of the
declared transitions of the table (:mod:`episervo.control.transitions`), whose target is the
next phase;
the command is then limited in velocity and acceleration.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..camera.model import Camera
from ..checks import check_pixels, check_positive, check_same_length
from ..errors import ConfigError, InputError
from ..params import flat_values, specs
from ..selfcal.refiner import CameraRefiner
from .config import ControllerConfig
from .laws import rotation_law
from .limits import apply_limits
from .measurement import DesiredView, Measurement
from .phases import PHASE_HANDLERS, Context, Outcome, PhaseHandler, RunMemory
from .transitions import NON_FINITE_COMMAND, STARVED, Transition, check_taken
from .types import ZERO_TWIST, ControllerState, Phase, Twist


#: the phases in which the robot turns in place (the refiner fits the image centre on them),
#: and those in which the refiner may change the mirror's shape (before translation)
TURNING = frozenset({Phase.ALIGN.value, Phase.ROTATE.value})
SHAPING = TURNING | {Phase.DISAMBIGUATE.value}


class EpipolarController:
    """Epipolar visual servoing of a holonomic robot with a central catadioptric camera.

    camera: the calibration the controller believes (it may differ from the true one).
    config: :class:`ControllerConfig` (``ControllerConfig.paper()`` for the paper's law).

    Call :meth:`step` once per frame with (N, 2) desired and current pixels of the same N
    features, and the seconds since the previous frame. Rows with NaN, or outside the mirror,
    are dropped and counted (``state.n_rejected``); wrong shapes raise InputError.
    """

    def __init__(self, camera: Camera, config: ControllerConfig | None = None):
        self._initial_camera = camera
        self.camera = camera
        self.config = config or ControllerConfig.default()
        self.reset()

    def reset(self) -> None:
        """Forget the run: back to the first phase, zero command, the camera given (a
        refined one is forgotten too)."""
        cfg = self.config
        self.camera = self._initial_camera
        self._handlers: dict[Phase, PhaseHandler] = {cls.phase: cls(cfg) for cls in PHASE_HANDLERS}
        self.state = ControllerState(
            phase=Phase.ALIGN if cfg.initial_alignment else Phase.ROTATE, reason="starting"
        )
        self.ctx = Context(
            config=cfg,
            camera=self.camera,
            state=self.state,
            run=RunMemory(xi_exit=cfg.xi_exit, heading_exit=cfg.heading_exit_rad),
            rotation=rotation_law(cfg.rotation_law)(cfg),
        )
        self._starved = 0
        self._desired = DesiredView()  # the desired half of the back-projection, kept
        self._handlers[self.state.phase].enter(self.ctx, None)
        self.refiner = (
            CameraRefiner(self.camera, cfg.selfcal, turning=TURNING, shaping=SHAPING)
            if cfg.selfcal.enabled
            else None
        )

    def reconfigure(self, config: ControllerConfig) -> None:
        """Run on with ``config`` from the next :meth:`step`, where the run is. Only its
        live parameters (gains and limits, read at every frame) may differ from the
        current ones; ConfigError naming the first that may not."""
        now = flat_values(self.config)
        fixed = [
            k
            for k, v in flat_values(config).items()
            if v != now[k] and not specs(ControllerConfig)[k].live
        ]
        if fixed:
            raise ConfigError(
                f"cannot change while the controller runs (only live parameters can): "
                f"{', '.join(fixed)}",
                key=fixed[0],
            )
        # every object of the machine that reads the configuration holds this one
        holders: list[Any] = [self, self.ctx, self.ctx.rotation, *self._handlers.values()]
        holders += [w for h in self._handlers.values() if (w := getattr(h, "law", None))]
        for h in holders:
            h.config = config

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
                raise InputError(
                    "ids", f"({md.shape[0]},) integers", f"shape {ids.shape} dtype {ids.dtype}"
                )
        self.ctx.ids = ids
        return self._step(md, ma, dt)

    # ------------------------------------------------------------------ the machine
    def _enter(self, phase: Phase, reason: str, m: Measurement | None) -> None:
        st = self.state
        st.phase = phase
        st.reason = reason
        st.entered_because = reason
        st.phase_time_s = 0.0
        self.ctx.phase_travel = 0.0
        if not phase.terminal:
            self._handlers[phase].enter(self.ctx, m)

    def _take(self, t: Transition, reason: str, m: Measurement) -> Outcome:
        """Follow transition ``t`` out of the current phase (KeyError if the table has no such
        row out of it); step the target phase on this frame if the transition is immediate."""
        check_taken(self.state.phase, t)
        self._enter(t.target, reason, m)
        if t.immediate:
            return self._handlers[t.target].step(self.ctx, m)
        return Outcome(ZERO_TWIST)

    def _step(self, md: np.ndarray, ma: np.ndarray, dt: float) -> Twist:
        cfg, st, ctx = self.config, self.state, self.ctx
        st.time_s += dt
        st.phase_time_s += dt
        st.frames += 1
        ctx.dt = dt
        # what the command in force did over the interval that just ended
        ctx.last_dtheta = ctx.prev_cmd.omega * dt
        ctx.phase_travel += ctx.prev_cmd.speed * dt
        if st.phase.terminal:
            ctx.prev_cmd = ZERO_TWIST
            return ZERO_TWIST
        handler = self._handlers[st.phase]
        refined = self.refiner is not None and self._refine(md, ma)
        m = Measurement(
            self.camera,
            md,
            ma,
            cfg.xi_on,
            need_l=handler.needs_common_line(),
            desired=self._desired,
            virtual_step=handler.virtual_step(),
        )
        st.n_pairs, st.n_rejected = m.n, m.n_rejected
        if refined and m.n >= 3:  # the phase starts over with the refined camera
            handler.enter(ctx, m)
        if m.n < cfg.min_pairs:
            self._starved += 1
            if self._starved >= cfg.starvation_frames:
                self._take(
                    STARVED,
                    f"only {m.n} usable pairs (need >= {cfg.min_pairs}) for {self._starved} frames",
                    m,
                )
            else:
                st.reason = f"waiting: {m.n} usable pairs < {cfg.min_pairs}; commanding zero"
            ctx.prev_cmd, ctx.last_dtheta = ZERO_TWIST, 0.0
            if st.phase is Phase.ROTATE:  # the next Psi has no previous one to compare with
                ctx.rotation.reset(st.sigma_s)
            return ZERO_TWIST
        self._starved = 0
        st.xi, st.sigma = m.xi, m.sigma
        st.heading_estimate = None
        out = handler.step(ctx, m)
        while out.transition is not None:
            out = self._take(out.transition, out.reason, m)
        if st.phase.terminal:
            cmd = ZERO_TWIST
        elif not _finite(out.twist):  # before the clamp hides it
            self._take(
                NON_FINITE_COMMAND,
                f"internal: non-finite command {out.twist} (xi={m.xi}, s={st.s})",
                m,
            )
            cmd = ZERO_TWIST
        else:
            cmd = apply_limits(out.twist, ctx.prev_cmd, cfg.limits, dt)
        ctx.prev_cmd = cmd
        return cmd

    def _refine(self, md: np.ndarray, ma: np.ndarray) -> bool:
        """Feed the refiner this frame; True if it changed the camera (then in use from this
        frame on: the phases read ``ctx.camera``, the desired view's cache is keyed on it)."""
        assert self.refiner is not None
        ctx = self.ctx
        new = self.refiner.observe(
            phase=self.state.phase.value, ids=ctx.ids, md=md, ma=ma, speed=ctx.prev_cmd.speed
        )
        self.state.selfcal = self.refiner.summary
        if new is None:
            return False
        self.camera = ctx.camera = new
        if ctx.run.arrival is not None:
            ctx.run.arrival.camera = new
        return True


def _finite(t: Twist) -> bool:
    """Whether every component of the command is finite (np.isfinite of its array)."""
    return math.isfinite(t.vx) and math.isfinite(t.vy) and math.isfinite(t.omega)
