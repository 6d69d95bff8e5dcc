"""The online refiner's parameters (the controller's ``selfcal.*`` keys)."""

from __future__ import annotations

from dataclasses import dataclass

from ..params import check_fields, param


@dataclass(frozen=True, kw_only=True)
class SelfCalConfig:
    """When the controller refines its camera from what it tracks (episervo.selfcal)."""

    enabled: bool = param(
        False,
        "refine the camera while the controller runs: the image centre and aspect from the "
        "features swept by the rotations in place, then the mirror's shape from the views "
        "before translation",
    )
    survey_deg: float = param(
        60.0,
        "while the image centre is not known, ALIGN first turns the robot in place through "
        "up to this angle (the features sweep the arcs the centre fit needs), then aligns; "
        "0: no survey turn",
        "deg",
        ge=0,
        le=360,
    )
    survey_rate_deg_s: float = param(30.0, "the survey turn's rate", "deg/s", gt=0)
    min_arc_deg: float = param(
        20.0, "a centre fit needs the tracks to have swept this median angle", "deg", gt=0
    )
    min_tracks: int = param(20, "a centre fit needs this many tracks", ge=3)
    min_track_points: int = param(8, "a track counts with this many points of one turn", ge=3)
    settle_frames: int = param(
        5,
        "a frame counts as rotation in place once this many commands in a row had no "
        "translation (a slow base still moving on the last one)",
        "frames",
        ge=1,
    )
    fit_every_frames: int = param(10, "frames between centre fits while turning", "frames", ge=1)
    huber_px: float = param(1.0, "Huber threshold of the centre fit", "px", gt=0)
    max_sigma_centre_px: float = param(
        0.25, "a centre is applied only if its 1-sigma is below this", "px", gt=0
    )
    max_sigma_aspect: float = param(
        1e-3, "an aspect is applied only if its 1-sigma is below this", gt=0
    )
    change_sigmas: float = param(
        3.0, "a fit changes the camera only if it differs by more than this many sigma", gt=0
    )
    shape: bool = param(True, "also refine the mirror's shape (b/a or xi) once the centre is known")
    max_rel_sigma_shape: float = param(
        0.02, "a shape is applied only if its 1-sigma is below this fraction of it", gt=0
    )
    min_residual_drop: float = param(
        0.1,
        "a refinement is applied only if it lowers its residual by this fraction",
        gt=0,
        lt=1,
    )
    max_points: int = param(200000, "rotation points kept at most (the oldest are kept)", ge=100)

    def __post_init__(self):
        check_fields(self)
