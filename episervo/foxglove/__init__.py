"""Foxglove for episervo: the live view's and the export's channels (see :mod:`.scene`).

Not part of the core: it imports the Foxglove SDK and OpenCV's image codecs."""

from .export import export_foxglove
from .plots import PLOT_SCHEMAS
from .scene import SceneBuilder, ViewOptions

__all__ = ["PLOT_SCHEMAS", "SceneBuilder", "ViewOptions", "export_foxglove"]
