"""Feature tracking on panoramic images (OpenCV): desired <-> current correspondences.

Part of the library but not of its pure core: this package imports OpenCV.
"""

from .tracker import Matches, PanoramicTracker, TrackerConfig, TrackerStatus

__all__ = ["Matches", "PanoramicTracker", "TrackerConfig", "TrackerStatus"]
