"""Driver SDK: connect a real camera or base to episervo without touching the controller.

A camera driver implements :meth:`CameraDriver.grab` (and gives its calibration); a base
driver implements :meth:`BaseDriver.apply`. ``run_camera`` / ``run_base`` do the rest: the
Zenoh session, the keys of docs/protocol.md, liveliness, status counters, malformed-message
accounting and, for bases, the safety rules (:class:`~episervo.drivers.safety.BaseSafety`:
deadman, rejection of NaN/inf and out-of-range commands, clamping, acceleration limits,
latched e-stop), so a driver cannot forget them.
"""

from __future__ import annotations

import abc
import threading
import time
from typing import Callable

import numpy as np

from ..camera import HyperbolicCamera
from ..control.types import Twist
from ..messages import CalibrationMsg, EstopMsg, ImageMsg, OdometryMsg, TwistMsg
from ..transport import Service, ZenohOptions, log
from .safety import BaseSafety, SafetyConfig


class CameraDriver(abc.ABC):
    """A panoramic camera. ``calibration`` is its HyperbolicCamera; ``mount_height`` metres."""

    calibration: HyperbolicCamera
    mount_height: float | None = None

    @abc.abstractmethod
    def grab(self) -> np.ndarray | None:
        """The next frame: (H, W) uint8 mono or (H, W, 3) uint8 BGR; None if none is ready."""

    def close(self) -> None:
        """Release the device."""


class BaseDriver(abc.ABC):
    """A holonomic base."""

    @abc.abstractmethod
    def apply(self, twist: Twist) -> None:
        """Send this velocity (robot frame, m/s and rad/s) to the motors. Called at the
        driver's rate with the output of the safety rules: zero when commands stop, when the
        e-stop is latched, or when a command was rejected."""

    def odometry(self) -> tuple[float, float, float] | None:
        """The wheel odometry pose (x m, y m, theta rad), if the base has one."""
        return None

    def close(self) -> None:
        """Stop the motors and release the device."""


def run_camera(driver: CameraDriver, opt: ZenohOptions, rate_hz: float = 30.0,
               stop: threading.Event | None = None) -> int:
    """Publish ``driver.grab()`` frames at up to ``rate_hz`` and serve the calibration."""
    with Service("camera", opt, stop) as svc:
        calib = CalibrationMsg.from_camera(driver.calibration, 0.0, driver.mount_height)
        svc._decls.append(svc.session.declare_queryable(
            svc.keys.calibration, lambda q: q.reply(svc.keys.calibration, calib.encode())))
        pub, pub_cal = svc.publisher(svc.keys.image), svc.publisher(svc.keys.calibration)
        seq, nxt, last_cal = 0, time.monotonic(), 0.0
        try:
            while not svc.stop.is_set():
                if time.monotonic() - last_cal > 1.0:
                    svc.put(pub_cal, calib)
                    last_cal = time.monotonic()
                img = driver.grab()
                if img is not None:
                    seq += 1
                    try:
                        svc.put(pub, ImageMsg.from_array(img, time.time(), seq))
                    except ValueError as exc:
                        svc.counters.inc("bad_frames")
                        log.error("camera driver: bad frame: %s", exc)
                nxt += 1.0 / rate_hz
                svc.stop.wait(max(0.0, nxt - time.monotonic()))
        finally:
            driver.close()
    return 0


def subscribe_safety(svc: Service, guard: BaseSafety, lock, now: Callable[[], float],
                     on_command: Callable[[TwistMsg, bool], None] | None = None) -> None:
    """Feed ``cmd_vel`` and ``estop`` of ``svc``'s robot into ``guard`` (under ``lock``, a Lock
    or Condition shared with whatever reads ``guard``); ``now()`` is the guard's clock, s.
    Rejected commands are counted and logged (rate-limited); ``on_command(msg, accepted)``
    runs under the lock after each command."""

    def on_cmd(m: TwistMsg) -> None:
        with lock:
            ok, why = guard.command(Twist(m.vx, m.vy, m.omega), now())
            if on_command is not None:
                on_command(m, ok)
        if not ok:
            svc.warn_counted("commands_rejected", "rejected command seq %d: %s", m.seq, why)

    def on_estop(m: EstopMsg) -> None:
        with lock:
            if m.engage:
                guard.engage_estop(m.reason or "")
            else:
                guard.release_estop()
        log.warning("%s: e-stop %s%s", svc.name, "ENGAGED" if m.engage else "released",
                    f": {m.reason}" if m.engage and m.reason else "")

    svc.subscribe(svc.keys.cmd_vel, TwistMsg, on_cmd)
    svc.subscribe(svc.keys.estop, EstopMsg, on_estop)


def run_base(driver: BaseDriver, opt: ZenohOptions, rate_hz: float = 50.0,
             safety: SafetyConfig | None = None, stop: threading.Event | None = None,
             name: str = "base") -> int:
    """Feed ``driver.apply`` at ``rate_hz`` from cmd_vel through the safety rules; publish
    odometry (the driver's, or the integral of what was applied)."""
    from ..frames import integrate_body_twist

    guard = BaseSafety(safety)
    lock = threading.Lock()
    with Service(name, opt, stop) as svc:
        t0 = time.monotonic()

        subscribe_safety(svc, guard, lock, lambda: time.monotonic() - t0)
        svc.extra_status = lambda: {"estop": guard.estopped, "safety": dict(guard.counters)}
        pub = svc.publisher(svc.keys.odom)
        pose, seq, dt = (0.0, 0.0, 0.0), 0, 1.0 / rate_hz
        nxt = time.monotonic()
        try:
            while not svc.stop.is_set():
                now = time.monotonic() - t0
                with lock:
                    out = guard.output(now, dt)
                    timed_out = guard.timed_out(now)
                driver.apply(out)
                svc.counters.inc("applied_nonzero" if out != Twist() else "applied_zero")
                odo = driver.odometry()
                pose = odo if odo is not None else integrate_body_twist(pose, out.vx, out.vy,
                                                                        out.omega, dt)
                seq += 1
                svc.put(pub, OdometryMsg(now, seq, pose[0], pose[1], pose[2], out.vx, out.vy,
                                         out.omega, guard.estopped, timed_out))
                nxt += dt
                svc.stop.wait(max(0.0, nxt - time.monotonic()))
        finally:
            driver.apply(Twist())
            driver.close()
    return 0
