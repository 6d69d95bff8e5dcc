"""Online self-calibration (pure: numpy only): the camera refined from what the controller
tracks, with no pattern. ``rotation_centre`` (centre and aspect from a rotation in place),
``radial`` (the mirror's shape from aligned translation pairs), ``refiner`` (the online
accumulator the controller feeds), ``config`` (its parameters)."""

from .config import SelfCalConfig
from .radial import ShapeFit, fit_radial_shape, shape_name, shape_of, with_shape
from .refiner import CameraRefiner, RefinerSummary, with_centre
from .rotation_centre import CentreFit, ellipse_residual_px, fit_rotation_centre

__all__ = [
    "CameraRefiner",
    "CentreFit",
    "RefinerSummary",
    "SelfCalConfig",
    "ShapeFit",
    "ellipse_residual_px",
    "fit_radial_shape",
    "fit_rotation_centre",
    "shape_name",
    "shape_of",
    "with_centre",
    "with_shape",
]
