"""Controller configuration: gains, thresholds and limits, with defaults that work.

Two presets: :meth:`ControllerConfig.default` (initial alignment on, eq. 7 with the sign and step
from virtual rotations of the current view, heading re-checked during translation, a line
search along the baseline at the end) and :meth:`ControllerConfig.paper`
(the paper's laws exactly: eq. 7 on xi, then eq. 8, no alignment, no re-rotation).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError
from .laws import rotation_law_names, translation_law_names
from .limits import TwistLimits

ROTATION_LAWS = rotation_law_names()
TRANSLATION_LAWS = translation_law_names()


@dataclass(frozen=True)
class ControllerConfig:
    """All controller parameters. Units: seconds, metres, radians, pixels (px).

    Rotation (eq. 7, omega = -alpha * sigma_s * Psi):
      rotation_law:
        "xi"     -- the paper: Psi = xi (eq. 5), sigma_s = sign(d xi / d theta) from the change
                    of xi over the last commanded rotation.
        "sigma3" -- as "xi" but Psi = sigma_3 of M on unit directions, about 0.85 * |heading
                    error| at any distance from the goal (xi = sigma_3^2 / sigma_2 grows as
                    1/sigma_2 near the goal, so one gain cannot serve a whole run).
        "newton" -- (default) sigma_s and Psi from *virtual* rotations of the current view by
                    +/- virtual_step_rad: sigma_s = sign(xi(+d) - xi(-d)) and Psi = |xi'/xi''|,
                    the Newton step to the minimum of xi. Needs no motion to know the sign, so
                    it does not chatter at xi's noise floor; Psi is in radians.
      alpha: rad/s per unit of Psi (1/s for "newton" and "sigma3").
      xi_enter: ROTATE hands over once xi < xi_enter on ``enter_frames`` consecutive frames
        ("newton" also once |Psi| < heading_enter_rad).
      xi_exit / heading_exit_rad: during TRANSLATE, xi (resp. |Psi| for "newton") above it on
        ``enter_frames`` frames sends the robot back to ROTATE (hysteresis) -- only when
        ``recheck_heading``. heading_exit_rad (2 deg) is loose on purpose: translation reads
        the derotated view, so a small heading error does not bend the path; tracked features
        make the estimate wander by tenths of a degree as the robot moves; the final check at the
        goal (heading_done_rad) sets the heading. After max_drift_rotations such re-rotations
        the run FAILS ("heading keeps drifting").
      heading_done_rad: before DONE (any law) the planar fit's heading estimate -- at its most
        precise at the goal -- must be within max(this, done_z standard errors), else ROTATE
        again (recheck_heading), at most final_rotations times.
      rotate_window_frames: ROTATE also hands over when the mean of Psi over a window of this
        many frames is not 10 % below the window before: xi has reached its noise floor --
        provided xi < xi_floor_max; a stall above it is a local minimum and FAILS.
      max_step_fraction: laws whose error is an angle or a distance (the "newton" rotation,
        ALIGN, the "signed" translation) command at most this fraction of it per frame
        (gain <= fraction / dt): stable under up to 5 frames of actuation delay at any frame
        rate.
      max_rotation_rad: total rotation in one ROTATE phase after which it FAILS ("xi not
        decreasing").
    Alignment (default controller): rotate with omega = -align_gain * heading_estimate, the
      estimate being the virtual rotation of the current view that minimises xi, until
      |estimate| < align_tolerance_rad.
    Disambiguation: move probe_distance at probe_speed toward the guessed epipole; keep it if
      the summed azimuth difference phi fell, else take the other.
    Translation: translation_law
        "signed" -- (default) v = -translate_gain * d * c, d the signed distance estimate along
                    the baseline (episervo.control.arrival), blended with the planar estimate
                    below planar_blend_m.
        "s"      -- the paper's eq. (8), v = -k * s_mean * c_d, k in (m/s)/px; proposes
                    arrival when s_mean < s_stop_px, or when the mean of s_mean over a window
                    of translate_window_frames is not 2 % below the window before once it is
                    below stall_fraction of its value at the start of translation (its noise
                    floor); FAILED if it stalls above that. line_search: once s_mean rises
                    10 % + s_rise_px + 4 x its frame-to-frame jitter above its lowest value
                    the robot has passed the minimum along the baseline: reverse and halve the
                    gain (down to a quarter); after max_reversals reversals, propose arrival.
    Arrival (both laws; the one test of DONE, episervo.control.arrival.arrival_test): s_mean
      <= done_floor_factor x the noise floor's s + s_stop_px; the planar distance estimate
      within max(done_z standard errors, done_distance_m), and with claim_z errors within
      claim_distance_m; the heading estimate within max(heading_done_rad, done_z errors), and
      with claim_z errors within claim_heading_rad. Otherwise the run ends STALLED, never DONE.
      kappa (the features' mean inverse depth, 1/m) converts the image offset to metres:
      kappa_prior until it is fitted over kappa_window_frames frames spanning
      kappa_min_travel_m of commanded motion, bounded to [kappa_min, kappa_max].
    Pairs: fewer than min_pairs usable pairs commands zero; after starvation_frames such frames
      in a row the controller FAILS.
    Every window and timeout counts processed frames or commanded motion, never seconds.
    """

    initial_alignment: bool = True
    recheck_heading: bool = True
    xi_on: str = "unit"
    rotation_law: str = "newton"
    alpha: float = 3.0
    virtual_step_rad: float = 2e-3
    xi_enter: float = 1e-9
    xi_exit: float = 1e-8
    heading_enter_rad: float = 2e-5
    heading_exit_rad: float = 0.035
    heading_done_rad: float = 1.7e-4
    final_rotations: int = 2
    max_drift_rotations: int = 5
    enter_frames: int = 3
    rotate_window_frames: int = 30
    xi_floor_max: float = 0.2
    max_rotation_rad: float = 3.0 * math.pi
    align_gain: float = 1.5
    align_tolerance_rad: float = math.radians(20.0)
    scan_steps: int = 90
    probe_speed: float = 0.1
    probe_distance: float = 0.05
    k: float = 0.2
    s_stop_px: float = 0.005
    translate_window_frames: int = 30
    stall_fraction: float = 0.1
    line_search: bool = True
    s_rise_px: float = 0.001
    max_reversals: int = 4
    min_pairs: int = 8
    starvation_frames: int = 15
    translation_law: str = "signed"
    translate_gain: float = 1.5
    planar_blend_m: float = 0.5
    max_step_fraction: float = 0.12
    done_z: float = 3.0
    claim_z: float = 4.0
    done_floor_factor: float = 1.5
    done_distance_m: float = 1e-3
    claim_distance_m: float = 0.02
    claim_heading_rad: float = math.radians(0.2)
    kappa_prior: float = 0.1
    kappa_window_frames: int = 30
    kappa_min_travel_m: float = 0.05
    kappa_min: float = 0.01
    kappa_max: float = 2.0
    limits: TwistLimits = field(default_factory=TwistLimits)

    def __post_init__(self):
        if self.rotation_law not in ROTATION_LAWS:
            raise ConfigError(
                f"must be one of {ROTATION_LAWS}, got {self.rotation_law!r}", key="rotation_law"
            )
        if self.translation_law not in TRANSLATION_LAWS:
            raise ConfigError(
                f"must be one of {TRANSLATION_LAWS}, got {self.translation_law!r}",
                key="translation_law",
            )
        if self.xi_on not in ("unit", "mirror"):
            raise ConfigError(f"must be 'unit' or 'mirror', got {self.xi_on!r}", key="xi_on")
        for name in (
            "alpha",
            "xi_enter",
            "xi_exit",
            "xi_floor_max",
            "max_rotation_rad",
            "align_gain",
            "align_tolerance_rad",
            "probe_speed",
            "probe_distance",
            "k",
            "s_stop_px",
            "virtual_step_rad",
            "heading_enter_rad",
            "heading_exit_rad",
            "heading_done_rad",
            "s_rise_px",
            "stall_fraction",
            "translate_gain",
            "planar_blend_m",
            "max_step_fraction",
            "done_z",
            "claim_z",
            "done_floor_factor",
            "done_distance_m",
            "claim_distance_m",
            "claim_heading_rad",
            "kappa_prior",
            "kappa_min_travel_m",
            "kappa_min",
            "kappa_max",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"must be a finite number > 0, got {v!r}", key=name)
        if self.xi_exit <= self.xi_enter:
            raise ConfigError(
                f"xi_exit ({self.xi_exit}) must exceed xi_enter ({self.xi_enter}) for hysteresis",
                key="xi_exit",
            )
        if int(self.min_pairs) < 8:
            raise ConfigError(
                f"must be >= 8 (eight pairs fix E), got {self.min_pairs}", key="min_pairs"
            )
        for name in (
            "enter_frames",
            "rotate_window_frames",
            "translate_window_frames",
            "starvation_frames",
            "kappa_window_frames",
            "final_rotations",
            "max_reversals",
            "max_drift_rotations",
        ):
            v = getattr(self, name)
            if not (
                isinstance(v, int)
                and not isinstance(v, bool)
                and v
                >= (0 if name in ("final_rotations", "max_reversals", "max_drift_rotations") else 1)
            ):
                raise ConfigError(
                    f"must be a whole number of frames >= 1 (counts: >= 0), got {v!r}", key=name
                )
        if int(self.scan_steps) < 8:
            raise ConfigError("scan_steps must be >= 8", key="scan_steps")
        if self.kappa_min >= self.kappa_max:
            raise ConfigError(
                f"kappa_min ({self.kappa_min}) must be below kappa_max ({self.kappa_max})",
                key="kappa_min",
            )

    @classmethod
    def default(cls, **overrides) -> "ControllerConfig":
        return cls(**overrides)

    @classmethod
    def paper(cls, **overrides) -> "ControllerConfig":
        """The paper's controller: eq. (7) on xi, one rotation then one translation."""
        base: dict[str, Any] = dict(
            initial_alignment=False,
            recheck_heading=False,
            rotation_law="xi",
            alpha=400.0,
            xi_enter=1e-8,
            xi_exit=1e-7,
            line_search=False,
            translation_law="s",
            # its windows as they always ran: "1 s" at 30 Hz, which the float sum of
            # dt first reached on the 31st frame (so its runs stay bit for bit the same)
            rotate_window_frames=31,
            translate_window_frames=31,
            starvation_frames=16,
        )
        base.update(overrides)
        return cls(**base)

    @classmethod
    def preset(cls, name: str, **overrides) -> "ControllerConfig":
        if name == "default":
            return cls.default(**overrides)
        if name == "paper":
            return cls.paper(**overrides)
        raise ConfigError(
            f"unknown controller {name!r}; expected 'default' or 'paper'", key="controller"
        )

    @classmethod
    def from_dict(
        cls, d: dict[str, Any], preset: str = "default", source: str | None = None
    ) -> "ControllerConfig":
        """Build from a mapping (e.g. a scenario's [controller] table); unknown keys are errors.

        A nested ``limits`` table sets :class:`TwistLimits` fields.
        """
        d = dict(d)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names - {"preset"})
        if unknown:
            raise ConfigError(
                f"unknown controller key(s) {unknown}; known: {sorted(names)}", source=source
            )
        preset = d.pop("preset", preset)
        lim = d.pop("limits", None)
        try:
            if lim is not None:
                lnames = {f.name for f in dataclasses.fields(TwistLimits)}
                bad = sorted(set(lim) - lnames)
                if bad:
                    raise ConfigError(
                        f"unknown limits key(s) {bad}; known: {sorted(lnames)}", source=source
                    )
                d["limits"] = TwistLimits(**lim)
            return cls.preset(preset, **d)
        except ConfigError as exc:
            if source and not exc.source:
                raise ConfigError(str(exc), source=source) from None
            raise
        except (TypeError, ValueError) as exc:
            raise ConfigError(str(exc), source=source) from None
