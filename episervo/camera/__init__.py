"""Central catadioptric cameras (docs/camera.md).

- :class:`HyperbolicCamera` (:mod:`.hyperbolic`): a pinhole and a hyperbolic mirror, the
  paper's camera, with mirror points on the hyperboloid;
- :class:`UnifiedCamera` (:mod:`.unified`): the unified (Mei) model with radial-tangential
  distortion, what OpenCV omnidir, Kalibr and camodocal calibrate. The hyperbolic camera is
  its exact special case (:meth:`HyperbolicCamera.to_unified`);
- :mod:`.model`: :data:`Camera`, either of them (what the core imports);
- :mod:`.mask`: the image area that sees the scene (rim, dead zone, hidden sectors);
- :mod:`.files`: :func:`load_calibration` for the project's files and the standard tools'.

Both cameras take and give the same arrays: ``project((N, 3) mirror-frame points, metres) ->
(N, 2) px`` and ``back_project((N, 2) px) -> (N, 3)`` viewing rays (mirror points for the
hyperbolic camera, unit rays for the unified one), NaN rows where there is no image.
"""

from .files import (
    CALIBRATION_SCHEMA,
    CALIBRATION_VERSION,
    calibration_dict,
    camera_from_dict,
    load_calibration,
    save_calibration,
)
from .hyperbolic import HyperbolicCamera, default_camera
from .mask import ImageArea
from .model import Camera
from .unified import UnifiedCamera

__all__ = [
    "CALIBRATION_SCHEMA",
    "CALIBRATION_VERSION",
    "Camera",
    "HyperbolicCamera",
    "ImageArea",
    "UnifiedCamera",
    "calibration_dict",
    "camera_from_dict",
    "default_camera",
    "load_calibration",
    "save_calibration",
]
