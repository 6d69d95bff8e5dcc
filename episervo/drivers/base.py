"""Base side of the driver SDK: :class:`BaseDriver` (what a device implements) and
:class:`BaseNode` (everything else): the same path for the simulated base and a real one.

Every command goes through the safety rules (:class:`~episervo.drivers.safety.BaseSafety`:
deadman, rejection of NaN/inf and out-of-range commands, clamping, acceleration limits,
latched e-stop), so a driver cannot forget them.

Clocks:
- realtime: ``apply(twist, dt)`` every ``1 / rate_hz`` s of wall time with the safety
  output; odometry (and the ground truth, if the driver has one) every ``publish_every``-th
  period.
- lockstep: the base owns simulated time. It publishes step k, waits for the command of step
  k (seq == k), applies it for one period ``1 / rate_hz`` and publishes step k + 1. If the
  command does not come within ``retry_s`` of wall time it publishes step k again, so a
  restarted pipeline picks the run up where it was.
  With ``delay_frames`` D > 0 (pipelined), step k applies the command of frame k - D (zero
  for the first D steps, each once its own frame is answered, so the frames enter the
  pipeline in order), as a real robot does: the camera renders frame k + 1 while the
  tracker and the controller work on frame k. A retry asks again for frame k - D (its pose
  message again); a frame the base no longer knows (it was restarted) is skipped with a
  zero command and counted (``lockstep_skipped``).
"""

from __future__ import annotations

import abc
import logging
import threading
import time
from pathlib import Path

from ..control.types import Twist
from ..errors import ConfigError
from ..frames import integrate_body_twist
from ..messages import OdometryMsg, PoseMsg, TwistMsg
from ..runtime import ZenohOptions
from ..runtime.params import configured
from .commands import subscribe_safety
from .device import DeviceNode
from .latch import Estop, Latch, latch_option
from .safety import BaseSafety, SafetyConfig
from .state import BaseState, LatestWriter, RecordFile

log = logging.getLogger("episervo")


class BaseDriver(abc.ABC):
    """A holonomic base."""

    @abc.abstractmethod
    def apply(self, twist: Twist, dt: float) -> None:
        """Send this velocity (robot frame, m/s and rad/s) to the motors for the next ``dt``
        seconds. Called with the output of the safety rules: zero when commands stop, when
        the e-stop is latched, or when a command was rejected."""

    def odometry(self) -> tuple[float, float, float] | None:
        """The wheel odometry pose (x m, y m, theta rad), if the base has one (else the node
        integrates what was applied)."""
        return None

    def ground_truth(self) -> tuple[float, float, float] | None:
        """Simulated bases: the true pose, published on ``sim/pose`` (it drives a simulated
        camera, and lockstep runs)."""
        return None

    def fault(self) -> str | None:
        """Why the base cannot be driven now, one line (None: it can). The node outputs zero
        while it lasts (not latched), says it in status and odometry; called every period."""
        return None

    def close(self) -> None:
        """Stop the motors and release the device."""


class BaseNode(DeviceNode):
    """Runs a :class:`BaseDriver` behind the safety rules (see the module docstring).

    safety: the rules (default :class:`SafetyConfig`), with ``params`` (a node's ``--param
    KEY=VALUE`` flags, what a launch file's ``[process.params]`` becomes) applied over them.
    latch_path: the e-stop latch file (:mod:`episervo.drivers.latch`); None: the robot's
    default one in this checkout's state folder, ``"none"``: in memory only. The base holds
    the file for its lifetime (ConfigError at once when another base holds it).
    state_path: the pose state a restarted simulated base resumes from."""

    def __init__(
        self,
        driver: BaseDriver,
        opt: ZenohOptions,
        *,
        clock: str = "realtime",
        rate_hz: float = 50.0,
        publish_every: int = 1,
        safety: SafetyConfig | None = None,
        retry_s: float = 0.5,
        max_steps: int = 0,
        delay_frames: int = 0,
        stop: threading.Event | None = None,
        name: str = "base",
        state_path: str | None = None,
        latch_path: str | Path | None = None,
        params: list[str] | None = None,
    ):
        if not rate_hz > 0 or publish_every < 1:
            raise ConfigError(
                f"base rate must be > 0 Hz and publish_every >= 1, got {rate_hz} "
                f"Hz and {publish_every}"
            )
        if not (isinstance(delay_frames, int) and delay_frames >= 0):
            raise ConfigError(f"delay_frames must be a whole number >= 0, got {delay_frames!r}")
        super().__init__(name, opt, clock, stop)
        self.driver, self.dt = driver, 1.0 / rate_hz
        self.delay_frames = delay_frames
        # the ground-truth pose messages of the last steps: what a pipelined retry re-sends
        self._sent: dict[int, PoseMsg] = {}
        self.publish_every, self.retry_s, self.max_steps = publish_every, retry_s, max_steps
        self.guard = BaseSafety(configured(safety or SafetyConfig(), params))
        self.declare_params(self.guard.config)  # served; safety rules are read at start
        self.lock = threading.Condition()  # the control loop's: never held for a disk write
        self.cmds: dict[int, TwistMsg] = {}
        self.seq, self.t = 0, 0.0
        self.pose = (0.0, 0.0, 0.0)  # integrated, for a driver without odometry
        self._t0 = time.monotonic()
        path = latch_option(latch_path, opt.robot, opt.connect[0] if opt.connect else None)
        #: the e-stop latch on disk (None: the latch lives in memory only)
        self.latch = Latch(path) if path is not None else None
        #: the e-stop: engage/release (saved without holding ``self.lock``)
        self.estop = Estop(self.guard, self.lock, self.latch, self.warn_counted)
        if self.latch is not None:
            engaged, why = self.latch.restore()
            if engaged:  # a base restarted while latched comes up latched
                self._restore_latch(why or "restored after a restart")
        self.state_path = state_path
        self._state_file: RecordFile | None = None
        # realtime: the pose state written on a thread of its own (the loop never waits)
        self._state_writer = (
            LatestWriter(self._write_state, f"{name}-state")
            if state_path and clock == "realtime"
            else None
        )
        #: the state a restarted base found (None on a first start): its driver may resume from
        #: ``restored.pose``
        self.restored = saved = self._load_state(state_path) if state_path else None
        if saved is not None and clock == "lockstep":  # simulated time goes on where it was
            self.seq, self.t = saved.seq, saved.t

    def _restore_latch(self, why: str) -> None:
        self.estop.latched_at_start(why)
        self.counters.inc("estop_restored")
        log.warning(
            "%s: e-stop latched at start: %s (`episervo estop release` releases it)",
            self.name,
            why,
        )

    def _load_state(self, path: str) -> BaseState | None:
        """The pose state a restarted base left (None on a first start, or when it cannot
        be read: that costs the pose only)."""
        try:
            self._state_file = RecordFile(path)
            rec = self._state_file.read()
            if not rec:  # made just now: a first start
                return None
            if rec.get("estop") is True and not self.guard.estopped:
                # a state file of an earlier version, which kept the latch too
                self._restore_latch(rec.get("estop_reason") or "restored after a restart")
            return BaseState.from_record(rec)
        except (OSError, ValueError) as exc:
            self.warn_counted("state_read_errors", "restart state %s ignored: %s", path, exc)
            return None

    def save_state(self) -> None:
        """The pose state (see :mod:`episervo.drivers.state`), not synced (realtime: on the
        state writer's thread); a write that fails costs that data only."""
        if not self.state_path:
            return
        rec = BaseState(list(self.odometry()), self.seq, self.t).record()
        if self._state_writer is not None:
            self._state_writer.put(rec)
        else:
            self._write_state(rec)

    def _write_state(self, rec: dict) -> None:
        assert self.state_path
        try:
            if self._state_file is None:
                self._state_file = RecordFile(self.state_path)
            self._state_file.write(rec, sync=False)
        except (OSError, ValueError) as exc:
            self.warn_counted("state_write_errors", "cannot write %s: %s", self.state_path, exc)

    def close_files(self) -> None:
        """Close the latch (giving up its lock) and the pose state, the last one written
        first; ``run`` and leaving the ``with`` block do it."""
        if self._state_writer is not None:
            self._state_writer.close()
            self._state_writer = None
        self.estop.close()
        if self._state_file is not None:
            self._state_file.close()
            self._state_file = None

    def __exit__(self, *exc) -> None:
        try:
            super().__exit__(*exc)
        finally:
            self.close_files()

    def now(self) -> float:
        """The safety rules' clock: simulated time in lockstep, wall time otherwise, s."""
        return self.t if self.clock == "lockstep" else time.monotonic() - self._t0

    def setup(self) -> None:
        subscribe_safety(
            self,
            self.guard,
            self.lock,
            self.now,
            self._on_command,
            self.estop.set,
            teleop=self.clock == "realtime",
        )
        self.pub_odom = self.publisher(self.keys.odom)
        self.pub_pose = (
            self.publisher(self.keys.pose) if self.driver.ground_truth() is not None else None
        )
        # a new session learns the routes to existing subscribers (a recorder started first)
        # shortly after it opens: publishing at once could lose the first messages
        self.wait_matched([p for p in (self.pub_odom, self.pub_pose) if p is not None])

    def _on_command(self, m: TwistMsg, ok: bool) -> None:  # runs under self.lock
        if self.clock == "lockstep":
            self.cmds[m.seq] = m if ok else TwistMsg(m.stamp, m.seq, 0.0, 0.0, 0.0)
            self.lock.notify_all()

    def status(self) -> dict:
        return {
            "seq": self.seq,
            "t": self.t,
            "pose": list(self.odometry()),
            "estop": self.guard.estopped,
            "estop_reason": self.guard.estop_reason if self.guard.estopped else None,
            "latch": {
                "path": str(self.latch.path) if self.latch else None,
                "error": self.latch.error if self.latch else None,
            },
            "safety": dict(self.guard.counters),
            "fault": self.guard.fault,
        }

    def _watch_fault(self) -> None:
        """Hand the driver's fault to the safety rules (zero while it lasts); said once when
        it comes and when it clears. Runs under ``self.lock``."""
        fault, was = self.driver.fault(), self.guard.fault
        if fault != was:
            self.guard.fault = fault
            what = f"{fault}: commanding zero" if fault else f"cleared (was: {was})"
            self.warn_counted("faults" if fault else "faults_cleared", "base fault %s", what)

    def odometry(self) -> tuple[float, float, float]:
        odo = self.driver.odometry()
        return tuple(odo) if odo is not None else self.pose

    def _apply(self, out: Twist) -> None:
        self.driver.apply(out, self.dt)
        self.pose = integrate_body_twist(self.pose, out.vx, out.vy, out.omega, self.dt)
        self.counters.inc("applied_nonzero" if out != Twist() else "applied_zero")

    def _publish(self, out: Twist) -> None:
        x, y, th = self.odometry()
        if self.pub_pose is not None:
            gx, gy, gth = self.driver.ground_truth()
            pm = PoseMsg(self.t, self.seq, gx, gy, gth)
            self.pub_pose.put(pm)
            if self.delay_frames:
                self._sent[self.seq] = pm
                self._sent.pop(self.seq - self.delay_frames - 1, None)
        self.pub_odom.put(
            OdometryMsg(
                stamp=self.t,
                seq=self.seq,
                x=x,
                y=y,
                theta=th,
                vx=out.vx,
                vy=out.vy,
                omega=out.omega,
                estop=self.guard.estopped,
                timed_out=self.guard.timed_out(self.now()),
                estop_reason=self.guard.estop_reason if self.guard.estopped else None,
                fault=self.guard.fault,
            )
        )
        # after the messages, so the file write is not on the path to the next frame (a
        # crash in between resumes from the step before, which was published too)
        self.save_state()

    def _release(self) -> None:
        try:
            self.driver.apply(Twist(), self.dt)
            self.driver.close()
        finally:
            self.close_files()

    def _run_lockstep(self) -> None:
        self.notify_on_stop(self.lock)  # a stop ends the wait for a command at once
        self._publish(Twist())
        while not self.stop.is_set():
            k = self.seq
            need = k - self.delay_frames  # the frame whose command this step applies
            # the first D steps apply nothing, but wait for their own frame's command: the
            # pipeline fills one frame at a time, so every stage sees the frames in order
            ready = need if need >= 0 else k
            with self.lock:
                ok = self.lock.wait_for(
                    lambda: ready in self.cmds or self.stop.is_set(), self.retry_s
                )
                cmd = self.cmds.pop(need, None) if need >= 0 else None
                for old in [s for s in self.cmds if s < need]:
                    del self.cmds[old]
                if self.stop.is_set():
                    break
                self._watch_fault()
                if ok and need < 0:
                    out = Twist()  # before the first command applies: stand still
                elif ok and cmd is not None:
                    self.guard.take(Twist(cmd.vx, cmd.vy, cmd.omega))  # this frame's, in order
                    out = self.guard.output(self.t, self.dt)
            if not ok or (need >= 0 and cmd is None):
                self.warn_counted(
                    "lockstep_retries",
                    "step %d: no command for frame %d within %.1f s, asking again",
                    k,
                    ready,
                    self.retry_s,
                )
                if ready == k:
                    self._publish(Twist())  # ask again for step k
                    continue
                if ready in self._sent and self.pub_pose is not None:
                    self.pub_pose.put(self._sent[ready])  # ask again for frame k - D
                    continue
                # a frame from before a restart: nobody can answer it any more
                self.counters.inc("lockstep_skipped")
                out = Twist()
            self._apply(out)
            self.seq = k + 1
            self.t = self.seq * self.dt
            self._publish(out)
            if self.max_steps and self.seq >= self.max_steps:
                break

    def _run_realtime(self) -> None:
        tick, nxt = 0, time.monotonic()
        while not self.stop.is_set():
            with self.lock:
                self._watch_fault()
                out = self.guard.output(self.now(), self.dt)
            self._apply(out)
            self.t = self.now()
            tick += 1
            if tick % self.publish_every == 0:
                self.seq += 1
                self._publish(out)
            nxt += self.dt
            self.stop.wait(max(0.0, nxt - time.monotonic()))


def run_base(
    driver: BaseDriver,
    opt: ZenohOptions,
    rate_hz: float = 50.0,
    safety: SafetyConfig | None = None,
    stop: threading.Event | None = None,
    clock: str = "realtime",
    publish_every: int = 1,
    name: str = "base",
    latch_path: str | Path | None = None,
    params: list[str] | None = None,
) -> int:
    """Run ``driver`` as the robot's base until ``stop`` is set (``latch_path`` and
    ``params`` as for :class:`BaseNode`: by default the robot's latch file)."""
    with BaseNode(
        driver,
        opt,
        clock=clock,
        rate_hz=rate_hz,
        publish_every=publish_every,
        safety=safety,
        stop=stop,
        name=name,
        latch_path=latch_path,
        params=params,
    ) as node:
        return node.run()
