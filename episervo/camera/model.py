"""The camera type the rest of the library takes: any of the central camera models.

:data:`Camera` is the union of :class:`~episervo.camera.hyperbolic.HyperbolicCamera` and
:class:`~episervo.camera.unified.UnifiedCamera`, which take and give the same arrays
(``project``, ``back_project``, the intrinsics, the image size and mask). It lives here, in
the pure core of the package, so that the core imports it without the calibration files'
readers (:mod:`episervo.camera.files`, the I/O edge).
"""

from __future__ import annotations

from typing import TypeAlias

from .hyperbolic import HyperbolicCamera
from .unified import UnifiedCamera

Camera: TypeAlias = HyperbolicCamera | UnifiedCamera

__all__ = ["Camera"]
