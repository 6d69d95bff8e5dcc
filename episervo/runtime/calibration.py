"""The camera's calibration as the tracker and the controller get it.

At start, a query on ``camera/calibration`` until the camera answers. From then on the node
also follows the camera's 1 Hz publication on the same key: the same calibration again is
simply counted (``received_Calibration``); a *different* one (another camera, or a camera
recalibrated mid-run) is **rejected**, counted (``calibration_rejected``), logged at a
bounded rate, and shown in the node's status (``calibration_changed``). The node keeps the
calibration it started with: its desired image, features and measures are in that camera's
geometry, so a restart is the way to take a new one (docs/protocol.md). In a deployment only
the camera role may publish or answer on the key (docs/security.md)."""

from __future__ import annotations

import msgspec

from ..camera import Camera
from ..messages import CalibrationMsg
from .node import Node


def _same(a: CalibrationMsg, b: CalibrationMsg) -> bool:
    """Equal but for the stamp."""
    return (
        msgspec.structs.replace(a, stamp=0.0).encode()
        == msgspec.structs.replace(b, stamp=0.0).encode()
    )


class CalibrationWatch:
    """The calibration a node runs with (``camera``), and what it did with later ones."""

    def __init__(self, node: Node, first: CalibrationMsg):
        self.node, self.first = node, first
        self.camera: Camera = first.to_camera()
        self.changed = False
        node.subscribe(node.keys.calibration, CalibrationMsg, self._on_calibration)

    def _on_calibration(self, m: CalibrationMsg) -> None:
        if _same(m, self.first):
            return
        self.changed = True
        self.node.warn_counted(
            "calibration_rejected",
            "a different calibration on %s rejected (fx %.6g -> %.6g, cx %.6g -> %.6g, "
            "%dx%d -> %dx%d); keeping the one this node started with: restart it to take "
            "a new calibration",
            self.node.keys.calibration,
            self.first.fx,
            m.fx,
            self.first.cx,
            m.cx,
            self.first.width,
            self.first.height,
            m.width,
            m.height,
        )

    def status(self) -> dict:
        return {"calibration_changed": self.changed}


def follow_calibration(node: Node, timeout_s: float) -> CalibrationWatch:
    """The calibrated camera (``.camera``), then watched for changes; TimeoutError naming
    the key when none answered in time."""
    calib = node.query_message(node.keys.calibration, CalibrationMsg, timeout_s)
    if calib is None:
        raise TimeoutError(f"no calibration on {node.keys.calibration} within {timeout_s:g} s")
    return CalibrationWatch(node, calib)
