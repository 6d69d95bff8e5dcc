"""The controller's message: its phase and measures, per frame."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

from .schema import ComputeMs, Message, Seq, Stamp, meta, wire

if TYPE_CHECKING:
    from ..control.types import ControllerState, Twist


@wire("episervo.ControllerState", 2)
class ControllerStateMsg(Message, frozen=True, kw_only=True):
    """The controller's phase and measures, per frame. v2: the terminal phase STALLED
    (stopped before the image could confirm arrival) and the arrival estimate
    (distance_estimate, noise_px); later, optional: the online calibration (selfcal_*,
    absent when it is off)."""

    stamp: Stamp
    seq: Seq
    phase: Literal["ALIGN", "ROTATE", "DISAMBIGUATE", "TRANSLATE", "DONE", "STALLED", "FAILED"]
    reason: str
    xi: Annotated[float, meta("auto-epipolar measure", finite=False)]
    s: Annotated[float, meta("summed bi-conic arc lengths", "px", finite=False)]
    n_pairs: int
    vx: Annotated[float, meta(unit="m/s")]
    vy: Annotated[float, meta(unit="m/s")]
    omega: Annotated[float, meta(unit="rad/s")]
    heading_estimate: Annotated[float | None, meta(unit="rad", finite=False)] = None
    compute_ms: ComputeMs = None
    distance_estimate: Annotated[
        float | None,
        meta(
            "the controller's estimate of the distance to the goal, from the image (TRANSLATE on)",
            "m",
            finite=False,
        ),
    ] = None
    noise_px: Annotated[
        float | None, meta("its estimate of the per-pair measurement noise", "px", finite=False)
    ] = None
    desired_stamp: Annotated[
        float | None,
        meta(
            "the desired image this state is for: its Matches' desired_stamp (absent: the "
            "one loaded at the tracker's start)",
            "s",
        ),
    ] = None
    selfcal_cx: Annotated[
        float | None, meta("online calibration (selfcal.enabled): image centre in use, x", "px")
    ] = None
    selfcal_cy: Annotated[float | None, meta("image centre in use, y", "px")] = None
    selfcal_aspect: Annotated[float | None, meta("fx / fy in use")] = None
    selfcal_centre_sigma_px: Annotated[
        float | None, meta("1-sigma of the last centre fit (absent before one)", "px")
    ] = None
    selfcal_shape: Annotated[
        float | None, meta("the mirror's shape in use: b/a (hyperbolic) or xi (unified)")
    ] = None
    selfcal_shape_sigma: Annotated[
        float | None, meta("1-sigma of the shape fit (absent before one)")
    ] = None
    selfcal_applied: Annotated[
        int | None, meta("refinements applied to the camera so far (centre fits + shape)")
    ] = None

    @classmethod
    def from_state(
        cls,
        st: "ControllerState",
        cmd: "Twist",
        *,
        stamp: float,
        seq: int,
        reason: str | None = None,
        compute_ms: float | None = None,
        desired_stamp: float | None = None,
    ) -> "ControllerStateMsg":
        """The message of the controller's state ``st`` (episervo.control) after the frame
        ``stamp``/``seq``, with the command ``cmd`` it sent (reason: ``st.reason`` unless
        given; compute_ms: the step's time; desired_stamp: the Matches' own)."""
        a, h = st.arrival, st.heading_estimate
        return cls(
            stamp=stamp,
            seq=seq,
            phase=st.phase.value,
            reason=st.reason if reason is None else reason,
            xi=float(st.xi),
            s=float(st.s),
            n_pairs=int(st.n_pairs),
            vx=cmd.vx,
            vy=cmd.vy,
            omega=cmd.omega,
            heading_estimate=None if h is None else float(h),
            compute_ms=compute_ms,
            distance_estimate=None if a is None else float(a.distance_m),
            noise_px=None if a is None else float(a.noise_px),
            desired_stamp=desired_stamp,
            **({} if st.selfcal is None else st.selfcal.wire_fields()),
        )
