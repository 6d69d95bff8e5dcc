"""An in-process simulated run written as a launch's recording would hold it (MCAP): the
calibration the controller was given on ``camera/calibration``, the controller's parameters,
and per frame the tracker's Matches (ids, desired and current pixels), the command on
``base/cmd_vel`` and the ControllerState. No images (ideal features), no processes: what
``episervo calib refine`` reads, made in a second (tests/test_calib_refine.py,
benchmarks/bench_calib_refine.py)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from episervo.messages import (
    CalibrationMsg,
    ControllerStateMsg,
    MatchesMsg,
    ParamsMsg,
    TwistMsg,
)
from episervo.params import flat_values
from episervo.recording import McapRecorder
from episervo.runtime.keys import Keys

from .runner import ClosedLoop, RunResult, drive_loop
from .scenario import Scenario


class _RecordingLoop(ClosedLoop):
    """The runner's loop (the same physics, timing and controller), each frame also written
    to ``rec`` under the keys of robot ``keys``."""

    def __init__(self, scenario: Scenario, rec: McapRecorder, keys: Keys):
        super().__init__(scenario, None, 15)
        self.rec, self.keys = rec, keys
        self._put(keys.calibration, CalibrationMsg.from_camera(self.ctrl_cam, stamp=0.0))
        values = json.dumps(flat_values(self.ctrl.config))
        self._put(keys.params("controller"), ParamsMsg(stamp=0.0, node="controller", values=values))

    def _put(self, key: str, msg) -> None:
        t = msg.stamp if hasattr(msg, "stamp") else 0.0
        self.rec.write(key, msg.encode(), int(t * 1e9))

    def frame(self) -> bool:
        end = super().frame()
        if self.stopped_by is None:
            self._write_frame()
        return end

    def _write_frame(self) -> None:
        seq, t, k = self.processed - 1, self.t, self.keys
        md, ma = self.md_all, self.ma_all
        seen = np.isfinite(md[:, 0]) & np.isfinite(ma[:, 0])
        ids = np.flatnonzero(seen).astype(np.int64)
        self._put(
            k.matches,
            MatchesMsg(
                stamp=t,
                seq=seq,
                status="OK",
                reason="",
                ids=ids,
                desired_px=md[seen],
                current_px=ma[seen],
                quality=np.ones(len(ids), np.float32),
            ),
        )
        c, st = self.cmd, self.ctrl.state
        self._put(k.cmd_vel, TwistMsg(t, seq, c.vx, c.vy, c.omega))
        self._put(k.state, ControllerStateMsg.from_state(st, c, stamp=t, seq=seq))


def record_scenario(scenario: Scenario, path: str | Path, robot: str = "sim") -> RunResult:
    """Run ``scenario`` in process (:func:`episervo_sim.runner.run_scenario`'s loop) and
    write its recording to ``path`` (MCAP, keys ``episervo/<robot>/...``). The calibration
    recorded is the one the controller was given (``run.calib_error_pct`` off the truth);
    the RunResult holds the true one (``camera``)."""
    t0 = time.perf_counter()
    rec = McapRecorder(path)
    try:
        return drive_loop(_RecordingLoop(scenario, rec, Keys(robot)), t0)
    finally:
        rec.close()


__all__ = ["record_scenario"]
