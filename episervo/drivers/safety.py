"""The base's safety rules as a pure object (no clock, no I/O): every base driver uses it.

Rules (docs/protocol.md, "Safety"):
- deadman: with no accepted command for ``timeout_s`` (default 0.5 s) the output is zero at
  once (no ramp: the motors' own braking takes over, as for the e-stop);
- commands with NaN/inf, or beyond ``reject_factor`` times a limit, are rejected (counted,
  the previous command stays in force until the deadman);
- accepted commands are clamped to the limits and the output is rate limited (acceleration);
- the e-stop latches: output zero until an explicit release, commands meanwhile are ignored;
- a fault of the device (``fault``, e.g. its odometry silent): output zero while it lasts,
  not latched; motion then resumes from zero, within the acceleration limits;
- teleoperation first: while a person's teleop commands flow (one accepted within the
  deadman time), the controller's are ignored, counted; once they stop for that long the
  controller's are taken again (as twist_mux arbitrates on ROS robots). The deadman, the
  limits and the e-stop hold for both alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..control.limits import TwistLimits, apply_limits
from ..control.types import ZERO_TWIST, Twist
from ..params import check_fields, nested, param

#: why the base's safety parameters cannot change while it runs
SAFETY_AT_START = "is a safety rule of the base, read at start (the run records it)"
#: the longest deadman timeout a configuration may give, seconds
DEADMAN_BOUND_S = 5.0
#: the highest reject_factor a configuration may give
REJECT_FACTOR_BOUND = 10.0
#: why a controller's command was not taken: a person teleoperates
TELEOPERATED = "teleoperated: a person's commands take priority while they flow"


@dataclass(frozen=True)
class SafetyConfig:
    """The base's safety rules (each parameter's meaning is declared with it)."""

    timeout_s: float = param(
        0.5,
        f"deadman: with no accepted command for this long the output is zero at once; at "
        f"most {DEADMAN_BOUND_S:g} s (a longer one is no deadman)",
        "s",
        gt=0,
        le=DEADMAN_BOUND_S,
        why=SAFETY_AT_START,
    )
    limits: TwistLimits = nested(TwistLimits, live=False, why=SAFETY_AT_START)
    reject_factor: float = param(
        3.0,
        f"commands beyond this multiple of a velocity limit are rejected, not clamped; at "
        f"most {REJECT_FACTOR_BOUND:g} (a higher one rejects nothing)",
        ge=1,
        le=REJECT_FACTOR_BOUND,
        why=SAFETY_AT_START,
    )

    def __post_init__(self):
        check_fields(self)


class BaseSafety:
    """Feed it commands with :meth:`command`, read what the motors get with :meth:`output`."""

    def __init__(self, config: SafetyConfig | None = None):
        self.config = config or SafetyConfig()
        self._cmd = ZERO_TWIST
        self._last_cmd_time: float | None = None
        self._out = ZERO_TWIST
        self.estopped = False
        self.estop_reason = ""
        #: the device's fault, one line (None: none): zero while it lasts
        self.fault: str | None = None
        self.counters = {
            "accepted": 0,
            "rejected_nonfinite": 0,
            "rejected_range": 0,
            "ignored_estop": 0,
            "timeouts": 0,
            "fault_zero": 0,
            "teleop_accepted": 0,
            "ignored_teleop": 0,
        }
        self._timed_out = True
        self._last_teleop_time: float | None = None

    def teleoperated(self, now: float) -> bool:
        """True while teleop commands flow: one accepted within the deadman time."""
        t = self._last_teleop_time
        return t is not None and now - t <= self.config.timeout_s

    def command(self, cmd: Twist, now: float, teleop: bool = False) -> tuple[bool, str]:
        """Offer a command at time ``now`` (seconds): the controller's, or a person's
        (``teleop``), which takes priority while it flows. Returns (accepted, reason)."""
        vals = (cmd.vx, cmd.vy, cmd.omega)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            self.counters["rejected_nonfinite"] += 1
            return False, f"non-finite command {vals}"
        lim, k = self.config.limits, self.config.reject_factor
        if math.hypot(cmd.vx, cmd.vy) > k * lim.v_max or abs(cmd.omega) > k * lim.omega_max:
            self.counters["rejected_range"] += 1
            return False, f"command {vals} beyond {k:g}x the limits"
        if self.estopped:
            self.counters["ignored_estop"] += 1
            return False, "e-stop latched"
        if teleop:
            self._last_teleop_time = now
            self.counters["teleop_accepted"] += 1
        elif self.teleoperated(now):
            self.counters["ignored_teleop"] += 1
            return False, TELEOPERATED
        self._cmd = cmd
        self._last_cmd_time = now
        self.counters["accepted"] += 1
        return True, "ok"

    def take(self, cmd: Twist) -> None:
        """Lockstep: drive with this command, one :meth:`command` accepted earlier (zero for
        one it rejected), rather than the newest: a pipelined base applies the command of an
        older frame while newer ones arrive. No effect while the e-stop is latched."""
        if not self.estopped:
            self._cmd = cmd

    def engage_estop(self, reason: str = "") -> None:
        self.estopped, self.estop_reason = True, reason or "engaged"
        self._cmd = ZERO_TWIST

    def release_estop(self) -> None:
        """Explicit release; motion resumes only with a new command."""
        self.estopped, self.estop_reason = False, ""
        self._cmd, self._last_cmd_time = ZERO_TWIST, None

    def timed_out(self, now: float) -> bool:
        return self._last_cmd_time is None or now - self._last_cmd_time > self.config.timeout_s

    def output(self, now: float, dt: float) -> Twist:
        """The twist to apply over the next ``dt`` seconds at time ``now``."""
        if self.estopped or self.fault is not None:
            self._out = ZERO_TWIST  # an e-stop or a fault stops at once, not on a ramp
            if not self.estopped:
                self.counters["fault_zero"] += 1
            return self._out
        timed_out = self.timed_out(now)
        if timed_out and not self._timed_out:
            self.counters["timeouts"] += 1
        self._timed_out = timed_out
        if timed_out:
            self._out = ZERO_TWIST
            return self._out
        self._out = apply_limits(self._cmd, self._out, self.config.limits, dt)
        return self._out
