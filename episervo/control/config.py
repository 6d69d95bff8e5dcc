"""Controller configuration: gains, thresholds and limits, with defaults that work.

Two presets: :meth:`ControllerConfig.default` (initial alignment on, the baseline-independent
rotation error sigma_3, heading re-checked during translation) and :meth:`ControllerConfig.paper`
(the paper's laws exactly: eq. 7 on xi, then eq. 8, no alignment, no re-rotation).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError
from .limits import TwistLimits

ROTATION_ERRORS = ("xi", "sigma3")


@dataclass(frozen=True)
class ControllerConfig:
    """All controller parameters. Units: seconds, metres, radians, pixels (px).

    Rotation (eq. 7, omega = -alpha * sigma_s * Psi):
      rotation_error: Psi = "xi" (the paper's eq. 5) or "sigma3" (the smallest singular value
        of M on unit directions, about 0.85 * |heading error| at any distance from the goal;
        xi = sigma3^2 / sigma2 grows as 1/sigma2 near the goal, so one gain cannot serve both
        ends of a run). alpha: rad/s per unit of Psi.
      xi_enter: ROTATE hands over once xi < xi_enter on ``enter_frames`` consecutive frames.
      xi_exit: during TRANSLATE, xi above it on ``enter_frames`` frames sends the robot back to
        ROTATE (hysteresis: xi_exit > xi_enter) -- only when ``recheck_heading``.
      rotate_stall_s: ROTATE also hands over when the mean of Psi over the last half of this
        span is not 10 % below the half before: xi has reached its noise floor. The exit threshold then rises to 3x that floor.
      max_rotation_rad: total rotation in one ROTATE phase after which it FAILS ("xi not
        decreasing").
    Alignment (default controller): rotate with omega = -align_gain * heading_estimate, the
      estimate being the virtual rotation of the current view that minimises xi, until
      |estimate| < align_tolerance_rad.
    Disambiguation: move probe_distance at probe_speed toward the guessed epipole; keep it if
      the summed azimuth difference phi fell, else take the other.
    Translation (eq. 8, v = -k * s_mean * c_d): k in (m/s)/px; DONE when s_mean < s_stop_px,
      or when the mean of s_mean over half of translate_stall_s is not 2 % below the half
      before, once it is below stall_fraction of its value at the start of translation (its
      noise floor); FAILED if it stalls above that.
    Pairs: fewer than min_pairs usable pairs commands zero; after starvation_timeout_s of that
      the controller FAILS.
    """

    initial_alignment: bool = True
    recheck_heading: bool = True
    xi_on: str = "unit"
    rotation_error: str = "sigma3"
    alpha: float = 3.0
    xi_enter: float = 1e-9
    xi_exit: float = 1e-8
    enter_frames: int = 3
    rotate_stall_s: float = 2.0
    max_rotation_rad: float = 3.0 * math.pi
    align_gain: float = 1.5
    align_tolerance_rad: float = math.radians(20.0)
    scan_steps: int = 180
    probe_speed: float = 0.1
    probe_distance: float = 0.05
    k: float = 0.2
    s_stop_px: float = 0.005
    translate_stall_s: float = 2.0
    stall_fraction: float = 0.05
    min_pairs: int = 8
    starvation_timeout_s: float = 0.5
    limits: TwistLimits = field(default_factory=TwistLimits)

    def __post_init__(self):
        if self.rotation_error not in ROTATION_ERRORS:
            raise ConfigError(f"must be one of {ROTATION_ERRORS}, got {self.rotation_error!r}",
                              key="rotation_error")
        if self.xi_on not in ("unit", "mirror"):
            raise ConfigError(f"must be 'unit' or 'mirror', got {self.xi_on!r}", key="xi_on")
        for name in ("alpha", "xi_enter", "xi_exit", "rotate_stall_s", "max_rotation_rad",
                     "align_gain", "align_tolerance_rad", "probe_speed",
                     "probe_distance", "k", "s_stop_px", "translate_stall_s", "stall_fraction"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"must be a finite number > 0, got {v!r}", key=name)
        if self.xi_exit <= self.xi_enter:
            raise ConfigError(f"xi_exit ({self.xi_exit}) must exceed xi_enter "
                              f"({self.xi_enter}) for hysteresis", key="xi_exit")
        if int(self.min_pairs) < 8:
            raise ConfigError(f"must be >= 8 (eight pairs fix E), got {self.min_pairs}",
                              key="min_pairs")
        if int(self.enter_frames) < 1 or int(self.scan_steps) < 8:
            raise ConfigError("enter_frames must be >= 1 and scan_steps >= 8")

    @classmethod
    def default(cls, **overrides) -> "ControllerConfig":
        return cls(**overrides)

    @classmethod
    def paper(cls, **overrides) -> "ControllerConfig":
        """The paper's controller: eq. (7) on xi, one rotation then one translation."""
        base = dict(initial_alignment=False, recheck_heading=False, rotation_error="xi",
                    alpha=400.0, xi_enter=1e-8, xi_exit=1e-7)
        base.update(overrides)
        return cls(**base)

    @classmethod
    def preset(cls, name: str, **overrides) -> "ControllerConfig":
        if name == "default":
            return cls.default(**overrides)
        if name == "paper":
            return cls.paper(**overrides)
        raise ConfigError(f"unknown controller {name!r}; expected 'default' or 'paper'",
                          key="controller")

    @classmethod
    def from_dict(cls, d: dict[str, Any], preset: str = "default",
                  source: str | None = None) -> "ControllerConfig":
        """Build from a mapping (e.g. a scenario's [controller] table); unknown keys are errors.

        A nested ``limits`` table sets :class:`TwistLimits` fields.
        """
        d = dict(d)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names - {"preset"})
        if unknown:
            raise ConfigError(f"unknown controller key(s) {unknown}; known: {sorted(names)}",
                              source=source)
        preset = d.pop("preset", preset)
        lim = d.pop("limits", None)
        try:
            if lim is not None:
                lnames = {f.name for f in dataclasses.fields(TwistLimits)}
                bad = sorted(set(lim) - lnames)
                if bad:
                    raise ConfigError(f"unknown limits key(s) {bad}; known: {sorted(lnames)}",
                                      source=source)
                d["limits"] = TwistLimits(**lim)
            return cls.preset(preset, **d)
        except ConfigError as exc:
            if source and not exc.source:
                raise ConfigError(str(exc), source=source) from None
            raise
        except (TypeError, ValueError) as exc:
            raise ConfigError(str(exc), source=source) from None
