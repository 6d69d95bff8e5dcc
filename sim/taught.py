"""The goal after ``teach``: the true pose at which the taught image was taken.

``episervo teach`` makes the tracker's next camera image the desired one; the tracker
announces it on ``tracker/desired`` stamped with that frame's stamp. The judge keeps the
recent ground-truth poses (``sim/pose``) and finds the one the frame was rendered at:

- lockstep: exactly, the pose with the frame's stamp (a frame carries its pose's stamp);
- realtime: the pose that had arrived last at the frame's capture time (both epoch s, on
  one host), known to within how far the robot moved between that pose and the next one;
  when that is more than half the run's tolerance the judge cannot say where the goal is.
"""

from __future__ import annotations

import bisect
import math
from collections import deque

from episervo.frames import wrap_angle
from episervo.messages import PoseMsg

#: poses kept, by arrival (at 100 Hz: 40 s; a taught frame is announced well within that)
HISTORY = 4096


class PoseHistory:
    """The last :data:`HISTORY` ground-truth poses and when each arrived (epoch s)."""

    def __init__(self) -> None:
        self.poses: deque[tuple[float, PoseMsg]] = deque(maxlen=HISTORY)
        self.by_stamp: dict[float, PoseMsg] = {}

    def add(self, m: PoseMsg, received: float) -> None:
        if len(self.poses) == self.poses.maxlen:
            self.by_stamp.pop(self.poses[0][1].stamp, None)
        self.poses.append((received, m))
        self.by_stamp[m.stamp] = m

    def frame_pose(
        self, stamp: float, tol_m: float, tol_deg: float
    ) -> tuple[list[float] | None, str]:
        """(pose [x m, y m, theta rad] or None, how it was found or why not) of the frame
        stamped ``stamp``. tol_m, tol_deg: the run's tolerance, which the uncertainty of a
        pose found by time must stay within half of."""
        m = self.by_stamp.get(stamp)
        if m is not None:
            return [m.x, m.y, m.theta], f"the pose of step {m.seq} (the frame's stamp)"
        times = [t for t, _ in self.poses]
        i = bisect.bisect_right(times, stamp)
        if i == 0:
            return None, "no ground-truth pose from before the taught frame was taken"
        if i == len(times):
            return None, "no ground-truth pose from after the taught frame was taken"
        p0, p1 = self.poses[i - 1][1], self.poses[i][1]
        moved = math.hypot(p1.x - p0.x, p1.y - p0.y)
        turned = abs(math.degrees(wrap_angle(p1.theta - p0.theta)))
        if moved > tol_m / 2 or turned > tol_deg / 2:
            return None, (
                f"the robot moved {moved * 1000:.1f} mm and turned {turned:.2f} deg while the "
                "taught frame was taken: its pose is not known to within the tolerance"
            )
        return [p0.x, p0.y, p0.theta], (
            f"the pose that had arrived at the frame's capture time (step {p0.seq}; "
            f"within {moved * 1000:.1f} mm, {turned:.2f} deg)"
        )
