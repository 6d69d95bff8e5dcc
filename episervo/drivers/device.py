"""What the camera and base nodes share: a clock (realtime or lockstep), its check, and a
run that always releases the device."""

from __future__ import annotations

import threading

from ..errors import ConfigError
from ..runtime import Node, ZenohOptions

CLOCKS = ("realtime", "lockstep")


class DeviceNode(Node):
    """A node around a device driver. Subclasses give ``_run_lockstep``, ``_run_realtime``
    and ``_release`` (stop and close the device: it runs however ``run`` ends)."""

    def __init__(
        self, name: str, opt: ZenohOptions, clock: str, stop: threading.Event | None = None
    ):
        if clock not in CLOCKS:
            raise ConfigError(f"{name} clock must be one of {CLOCKS}, got {clock!r}")
        super().__init__(name, opt, stop)
        self.clock = clock

    def run(self) -> int:
        try:
            if self.clock == "lockstep":
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            self._release()
        return 0

    def _run_lockstep(self) -> None:
        raise NotImplementedError

    def _run_realtime(self) -> None:
        raise NotImplementedError

    def _release(self) -> None:
        raise NotImplementedError
