"""The camera's calibration as the tracker and the controller get it: a query on
``camera/calibration`` until the camera answers."""

from __future__ import annotations

from ..camera import HyperbolicCamera
from ..messages import CalibrationMsg
from .node import Node


def fetch_camera(node: Node, timeout_s: float) -> HyperbolicCamera:
    """The calibrated camera; TimeoutError naming the key when none answered in time."""
    calib = node.query_message(node.keys.calibration, CalibrationMsg, timeout_s)
    if calib is None:
        raise TimeoutError(f"no calibration on {node.keys.calibration} within {timeout_s:g} s")
    return calib.to_camera()
