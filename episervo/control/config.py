"""Controller configuration: gains, thresholds and limits, with defaults that work.

Two presets: :meth:`ControllerConfig.default` (initial alignment on, eq. 7 with the sign and step
from virtual rotations of the current view, heading re-checked during translation, a line
search along the baseline at the end) and :meth:`ControllerConfig.paper`
(the paper's laws exactly: eq. 7 on xi, then eq. 8, no alignment, no re-rotation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError
from ..params import check_fields, flatten, nested, param, with_changes
from ..selfcal.config import SelfCalConfig
from .laws import rotation_law_names, translation_law_names
from .limits import TwistLimits

ROTATION_LAWS = rotation_law_names()
TRANSLATION_LAWS = translation_law_names()


#: why a controller parameter that is not live cannot change while it runs
_AT_START = "is read at start (the phases' tests and windows are built on it)"


def _p(default, doc, unit="", **kw):
    return param(default, doc, unit, why=kw.pop("why", _AT_START), **kw)


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """All controller parameters (units: seconds, metres, radians, pixels). Each field's
    meaning, unit and range is declared with it (docs/parameters.md lists them); how they
    work together:

    Rotation (eq. 7, omega = -alpha * sigma_s * Psi) by ``rotation_law``: "xi" (the paper:
    Psi = xi, sigma_s from the change of xi over the last commanded rotation), "sigma3" (Psi
    = sigma_3 of M on unit directions, about 0.85 |heading error| at any distance, where xi
    grows as 1/sigma_2 near the goal), "newton" (sigma_s and Psi from virtual rotations of
    the current view: the Newton step to the minimum of xi, in radians; it needs no motion
    to know the sign, so it does not chatter at xi's noise floor). ROTATE hands over on
    ``enter_frames`` frames below its threshold, or once Psi stops falling over a window
    (its noise floor, if xi < xi_floor_max; above, a local minimum: FAILED). During
    TRANSLATE the heading is re-checked with hysteresis (xi_exit, heading_exit_rad), and
    before DONE the heading estimate is checked against heading_done_rad.
    Alignment (default controller): rotate by the virtual rotation that minimises xi.
    Disambiguation: a probe toward the guessed epipole; kept if the summed azimuth
    difference fell, else the other.
    Translation by ``translation_law``: "signed" (the signed distance estimate along the
    baseline, episervo.control.arrival) or "s" (the paper's eq. 8 on s_mean, with its stall
    test and an optional line search that reverses and halves the gain past the minimum).
    Arrival (both laws; the one test of DONE, episervo.control.arrival.arrival_test): s at
    its noise floor, the distance and heading estimates consistent with zero (done_*) and
    bounded (claim_*); otherwise the run ends STALLED, never DONE. kappa (the features' mean
    inverse depth) converts the image offset to metres.
    Every window and timeout counts processed frames or commanded motion, never seconds.
    Live parameters (gains and limits) may change while the controller runs
    (:meth:`EpipolarController.reconfigure`): they are read at every frame.
    """

    initial_alignment: bool = _p(
        True, "ALIGN first: rotate to the heading estimate before ROTATE (any start heading)"
    )
    recheck_heading: bool = _p(
        True,
        "during TRANSLATE go back to ROTATE when the heading drifts (xi_exit, heading_exit_rad), "
        "and check the heading before DONE (heading_done_rad)",
    )
    xi_on: str = _p(
        "unit",
        "the points xi is measured on: unit directions or mirror points",
        choices=("unit", "mirror"),
    )
    rotation_law: str = _p(
        "newton",
        "the rotation law: xi (the paper's eq. 7 on xi), sigma3 (on sigma_3), newton "
        "(virtual rotations of the current view: sign and Newton step)",
        choices=ROTATION_LAWS,
    )
    alpha: float = _p(
        3.0,
        "rotation gain of eq. 7, omega = -alpha * sigma_s * Psi (newton: capped by "
        "max_step_fraction)",
        "rad/s per unit of Psi",
        gt=0,
        live=True,
    )
    virtual_step_rad: float = _p(
        2e-3, "newton: the virtual rotation of the current view on either side", "rad", gt=0
    )
    xi_enter: float = _p(
        1e-9, "ROTATE hands over once xi is below this on enter_frames frames", gt=0
    )
    xi_exit: float = _p(
        1e-8,
        "TRANSLATE goes back to ROTATE once xi is above this on enter_frames frames "
        "(recheck_heading; above xi_enter: hysteresis)",
        gt=0,
    )
    heading_enter_rad: float = _p(
        2e-5, "newton: ROTATE also hands over once abs(Psi) is below this", "rad", gt=0
    )
    heading_exit_rad: float = _p(
        0.035,
        "newton: TRANSLATE goes back to ROTATE once abs(Psi) is above this (recheck_heading); "
        "loose on purpose: translation reads the derotated view",
        "rad",
        gt=0,
    )
    heading_done_rad: float = _p(
        1.7e-4,
        "before DONE the heading estimate must be within max(this, done_z standard errors), "
        "else ROTATE again (recheck_heading)",
        "rad",
        gt=0,
    )
    final_rotations: int = _p(2, "re-rotations the check before DONE may ask for", ge=0)
    max_drift_rotations: int = _p(
        5, "re-rotations during TRANSLATE after which the run FAILS (heading keeps drifting)", ge=0
    )
    enter_frames: int = _p(3, "consecutive frames a threshold must hold", "frames", ge=1)
    rotate_window_frames: int = _p(
        30,
        "ROTATE also hands over when the mean of Psi over this many frames is not 10 % below "
        "the window before (xi at its noise floor)",
        "frames",
        ge=1,
    )
    xi_floor_max: float = _p(
        0.2, "a ROTATE stall with xi above this is a local minimum: FAILED", gt=0
    )
    max_rotation_rad: float = _p(
        3.0 * math.pi, "total rotation in one ROTATE phase after which it FAILS", "rad", gt=0
    )
    align_gain: float = _p(
        1.5,
        "ALIGN: omega = -align_gain * heading estimate (capped by max_step_fraction)",
        "1/s",
        gt=0,
        live=True,
    )
    align_tolerance_rad: float = _p(
        math.radians(20.0), "ALIGN ends once abs(heading estimate) is below this", "rad", gt=0
    )
    scan_steps: int = _p(90, "virtual rotations of a heading scan (ALIGN, re-checks)", ge=8)
    probe_speed: float = _p(
        0.1, "DISAMBIGUATE: speed of the probe toward the guessed epipole", "m/s", gt=0, live=True
    )
    probe_distance: float = _p(0.05, "DISAMBIGUATE: length of the probe", "m", gt=0)
    k: float = _p(
        0.2, "translation law s (eq. 8): v = -k * s_mean * c_d", "(m/s)/px", gt=0, live=True
    )
    s_stop_px: float = _p(
        0.005, "arrival: s_mean below this (law s: arrived); the arrival test's margin", "px", gt=0
    )
    translate_window_frames: int = _p(
        30, "window of the translation's stall and progress tests", "frames", ge=1
    )
    stall_fraction: float = _p(
        0.1,
        "law s: a stall is the noise floor once s_mean is below this fraction of its value at "
        "the start of translation (above it: FAILED)",
        gt=0,
    )
    line_search: bool = _p(
        True,
        "law s: once s_mean rises past its lowest value, reverse and halve the gain (down to a "
        "quarter)",
    )
    s_rise_px: float = _p(
        0.001,
        "line search: the rise above the lowest s_mean (besides 10 % and 4 x its jitter) that "
        "says the minimum was passed",
        "px",
        gt=0,
    )
    max_reversals: int = _p(4, "line search: reversals before arrival is proposed", ge=0)
    min_pairs: int = _p(8, "fewer usable pairs: command zero (eight pairs fix E)", ge=8)
    starvation_frames: int = _p(
        15, "frames in a row with fewer than min_pairs after which the run FAILS", "frames", ge=1
    )
    translation_law: str = _p(
        "signed",
        "the translation law: signed (on the signed distance estimate along the baseline) or s "
        "(the paper's eq. 8 on s_mean)",
        choices=TRANSLATION_LAWS,
    )
    translate_gain: float = _p(
        1.5,
        "law signed: v = -translate_gain * d * c (capped by max_step_fraction)",
        "1/s",
        gt=0,
        live=True,
    )
    planar_blend_m: float = _p(
        0.5, "law signed: blend in the planar estimate below this distance", "m", gt=0
    )
    max_step_fraction: float = _p(
        0.12,
        "laws on an angle or a distance command at most this fraction of it per frame (gain <= "
        "fraction / dt): stable under up to 5 frames of actuation delay at any rate",
        gt=0,
        live=True,
    )
    done_z: float = _p(
        3.0,
        "arrival: the distance and heading estimates within this many standard errors of zero",
        gt=0,
    )
    claim_z: float = _p(
        4.0,
        "arrival: with this many standard errors within claim_distance_m, claim_heading_rad",
        gt=0,
    )
    done_floor_factor: float = _p(
        1.5, "arrival: s_mean at most this times the noise floor's s, plus s_stop_px", gt=0
    )
    done_distance_m: float = _p(
        1e-3, "arrival: the distance estimate within max(this, done_z standard errors)", "m", gt=0
    )
    claim_distance_m: float = _p(
        0.02, "arrival: the distance bound with claim_z standard errors", "m", gt=0
    )
    claim_heading_rad: float = _p(
        math.radians(0.2), "arrival: the heading bound with claim_z standard errors", "rad", gt=0
    )
    kappa_prior: float = _p(
        0.1,
        "the features' mean inverse depth until it is fitted (image offset to metres)",
        "1/m",
        gt=0,
    )
    kappa_window_frames: int = _p(30, "kappa is fitted over this many frames", "frames", ge=1)
    kappa_min_travel_m: float = _p(
        0.05, "kappa is fitted once the window spans this much commanded motion", "m", gt=0
    )
    kappa_min: float = _p(0.01, "lowest fitted kappa", "1/m", gt=0)
    kappa_max: float = _p(2.0, "highest fitted kappa (above kappa_min)", "1/m", gt=0)
    limits: TwistLimits = nested(TwistLimits)
    selfcal: SelfCalConfig = nested(SelfCalConfig, live=False)

    def __post_init__(self):
        check_fields(self)
        if self.xi_exit <= self.xi_enter:
            raise ConfigError(
                f"xi_exit ({self.xi_exit}) must exceed xi_enter ({self.xi_enter}) for hysteresis",
                key="xi_exit",
            )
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
        """Build from a mapping (e.g. a scenario's [controller] table, a launch file's
        [process.params]): ``preset`` (or a "preset" key), then these parameters, checked
        (unknown keys are errors). A nested ``limits`` table, or dotted keys
        ("limits.v_max"), set :class:`TwistLimits` fields."""
        flat = flatten(dict(d))
        preset = flat.pop("preset", preset)
        return with_changes(cls.preset(preset), flat, source or "", "controller key")
