"""The controller's message: its phase and measures, per frame."""

from __future__ import annotations

from typing import Annotated, Literal

from .schema import ComputeMs, Message, Seq, Stamp, meta, wire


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
