"""Feature tracking on panoramic images (OpenCV): desired <-> current correspondences.

Part of the library but not of its pure core: this package imports OpenCV.
"""

from .tracker import PanoramicTracker, TrackerConfig
from .tracks import Matches, Tracks, TrackerStatus

__all__ = ["Matches", "PanoramicTracker", "TrackerConfig", "TrackerStatus", "Tracks"]
