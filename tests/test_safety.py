"""Base safety rules: deadman, rejection, clamping, acceleration, latched e-stop."""

import math

import pytest

from episervo.control import Twist, TwistLimits
from episervo.drivers import BaseSafety, SafetyConfig

LIM = TwistLimits(v_max=1.0, omega_max=1.0, a_max=2.0, alpha_max=4.0)


def run(s, t0, t1, dt=0.01):
    t, out = t0, None
    while t < t1 - 1e-12:
        out = s.output(t, dt)
        t += dt
    return out


def test_deadman_stops_at_the_timeout():
    s = BaseSafety(SafetyConfig(timeout_s=0.5, limits=LIM))
    assert s.command(Twist(0.5, 0, 0), 0.0)[0]
    assert run(s, 0.0, 0.5).vx == pytest.approx(0.5)  # still fed at 0.5 s
    assert s.output(0.51, 0.01) == Twist()  # the first period past it: zero
    assert s.counters["timeouts"] == 1


def test_nonfinite_and_out_of_range_rejected():
    s = BaseSafety(SafetyConfig(limits=LIM))
    for bad in (Twist(math.nan, 0, 0), Twist(0, math.inf, 0), Twist(0, 0, -math.inf)):
        ok, why = s.command(bad, 0.0)
        assert not ok and "non-finite" in why
    ok, why = s.command(Twist(5.0, 0, 0), 0.0)
    assert not ok and "beyond" in why
    assert s.counters["rejected_nonfinite"] == 3 and s.counters["rejected_range"] == 1
    assert run(s, 0.0, 0.2) == Twist()


def test_clamped_and_rate_limited():
    s = BaseSafety(SafetyConfig(limits=LIM))
    assert s.command(Twist(2.0, 0.0, -2.0), 0.0)[0]  # within 3x: clamped
    out = s.output(0.0, 0.1)
    assert out.vx == pytest.approx(0.2) and out.omega == pytest.approx(-0.4)  # ramp
    run(s, 0.1, 0.3)
    assert s.command(Twist(2.0, 0.0, -2.0), 0.3)[0]  # keep the deadman fed
    out = run(s, 0.3, 0.55)
    assert out.vx == pytest.approx(1.0) and out.omega == pytest.approx(-1.0)


def test_estop_latches_until_released():
    s = BaseSafety(SafetyConfig(limits=LIM))
    s.command(Twist(0.5, 0, 0), 0.0)
    run(s, 0.0, 0.3)
    s.engage_estop("test")
    assert s.output(0.3, 0.01) == Twist()  # at once
    assert s.command(Twist(0.5, 0, 0), 0.31) == (False, "e-stop latched")
    assert run(s, 0.31, 0.4) == Twist()
    s.release_estop()
    assert run(s, 0.4, 0.5) == Twist()  # no motion without a new command
    assert s.command(Twist(0.5, 0, 0), 0.5)[0]
    assert run(s, 0.5, 0.9).vx == pytest.approx(0.5)


def test_teleop_goes_first_while_it_flows_then_the_controller_again():
    s = BaseSafety(SafetyConfig(timeout_s=0.5))
    ctl, person = Twist(0.0, 0.3, 0.0), Twist(0.3, 0.0, 0.0)
    assert s.command(ctl, 0.0) == (True, "ok")
    assert s.command(person, 0.1, teleop=True) == (True, "ok")
    assert s.teleoperated(0.1) and s.teleoperated(0.6) and not s.teleoperated(0.61)
    # the controller's commands wait while the person's flow: the output follows the person
    for k in range(1, 20):
        t = 0.1 + 0.05 * k
        ok, why = s.command(ctl, t)
        assert not ok and why.startswith("teleoperated")
        assert s.command(person, t, teleop=True)[0]
        out = s.output(t, 0.05)
        assert out.vy == 0.0 and out.vx > 0.0
    assert s.counters["ignored_teleop"] == 19 and s.counters["teleop_accepted"] == 20
    # the person lets go: after the deadman time the controller's commands are taken again
    t_last = 0.1 + 0.05 * 19
    assert not s.command(ctl, t_last + 0.4)[0]
    assert s.command(ctl, t_last + 0.51) == (True, "ok")
    assert not s.teleoperated(t_last + 0.51)


def test_teleop_obeys_the_estop_the_limits_and_the_deadman():
    s = BaseSafety(SafetyConfig(timeout_s=0.5, limits=LIM))
    s.engage_estop("test")
    assert s.command(Twist(0.3, 0.0, 0.0), 0.0, teleop=True) == (False, "e-stop latched")
    assert not s.teleoperated(0.0)  # a refused command is no teleoperation
    s.release_estop()
    assert not s.command(Twist(float("nan"), 0.0, 0.0), 0.0, teleop=True)[0]
    assert not s.command(Twist(100.0, 0.0, 0.0), 0.0, teleop=True)[0]
    assert s.command(Twist(2.0, 0.0, 0.0), 1.0, teleop=True)[0]  # over the limit: clamped
    assert 0.9 < run(s, 1.0, 1.5).vx <= LIM.v_max
    assert s.output(1.51, 0.01) == Twist(0.0, 0.0, 0.0)  # its deadman: zero at once
