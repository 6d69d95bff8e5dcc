"""``episervo calib refine``: the online refiner (:class:`episervo.selfcal.CameraRefiner`)
run over a recorded run, frame by frame as the controller would have fed it.

Per recorded frame (the tracker's Matches, by seq): the track ids and the current and
desired pixels; the phase the controller was in when that frame reached it (the phase its
state stated after the frame before: a frame is handled by the phase left by the last one);
and the translation speed of the command in force over the interval that just ended (the
previous frame's ``base/cmd_vel``, else its ControllerState's vx, vy). The calibration the
refiner starts from is the recording's ``camera/calibration`` or one given; its thresholds
are the recorded controller's ``selfcal.*`` parameters (else the defaults). A run recorded
with ``controller.selfcal.enabled=true`` gives the same estimates as the controller made.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .camera.model import Camera
from .control import ControllerConfig, Phase
from .control.controller import SHAPING, TURNING
from .errors import ConfigError
from .messages import CalibrationMsg, ControllerStateMsg, MatchesMsg, TwistMsg
from .params import with_changes
from .recording import RecordingError, decoded_on, read_recording, set_name
from .recording.params import latest_params
from .selfcal import CameraRefiner, CentreFit, RefinerSummary, SelfCalConfig

UNOBSERVABLE = (
    "not observable under planar motion: the scale of tan(elevation) (the mean focal length "
    "and the mirror's shape together, along one direction: stretching the world vertically "
    "looks the same); kept from the given calibration, it does no harm to the servo"
)


@dataclass(frozen=True, kw_only=True)
class Frame:
    """One recorded frame as the refiner takes it: phase (the controller's, when the frame
    reached it), ids (N,), md, ma (N, 2) desired and current pixels, speed (m/s, the
    translation commanded over the interval before it)."""

    seq: int
    phase: str
    ids: np.ndarray
    md: np.ndarray
    ma: np.ndarray
    speed: float


@dataclass(kw_only=True)
class RefineResult:
    """given: the calibration the refiner started from (calibration_source says where it
    came from); camera: the one it ended with; summary: what it estimated and why it applied
    it or not; centre_fit, centre_note: the centre fit the camera stands on (applied or
    confirmed) and its note, or None; frames: recorded frames fed; still_turning: those in a
    turning phase with no translation commanded (what the centre fit can use)."""

    recording: str
    calibration_source: str
    given: Camera
    camera: Camera
    summary: RefinerSummary
    centre_fit: CentreFit | None
    centre_note: str
    frames: int
    still_turning: int

    @property
    def estimated(self) -> bool:
        """Whether anything was estimated that a file may stand on: the centre applied or
        confirmed (the shape needs the centre)."""
        return self.centre_fit is not None

    def why_not(self) -> str:
        """Why nothing was estimated (one line, for people)."""
        n = self.still_turning
        if self.summary.centre_tried is None:  # never enough turning frames for one fit
            return (
                f"the recording has no rotation in place to fit ({n} frame{'s' * (n != 1)} "
                "in ALIGN or ROTATE with no translation commanded): the features' circles "
                "about the image centre show only while the robot turns in place"
            )
        return f"from {n} frame{'s' * (n != 1)} of rotation in place, {self.summary.centre_note}"


def _by_seq(msgs) -> dict:
    out: dict = {}
    for m in msgs:
        out.setdefault(m.seq, m)  # lockstep retries repeat a seq: first wins
    return out


def recorded_frames(messages, initial_phase: str) -> list[Frame]:
    """The frames of a recording's messages (RecordedMessage tuples), in seq order; the
    first frame's phase is ``initial_phase`` (the controller's first). RecordingError when
    there are no Matches with pairs, or no controller states to tell the phases."""
    matches = _by_seq(decoded_on(messages, "/tracker/matches", MatchesMsg))
    states = _by_seq(decoded_on(messages, "/controller/state", ControllerStateMsg))
    cmds = _by_seq(decoded_on(messages, "/base/cmd_vel", TwistMsg))
    if not any(len(m.ids) for m in matches.values()):
        raise RecordingError(
            "no tracker/matches messages with pairs: there is nothing to refine from "
            "(record the tracker's key)"
        )
    if not states:
        raise RecordingError(
            "no controller/state messages: the phases (which frames turn in place) are "
            "unknown (record the controller's key)"
        )
    frames, phase, speed = [], initial_phase, 0.0
    for seq in sorted(matches):
        m = matches[seq]
        order = np.argsort(m.ids, kind="stable")
        frames.append(
            Frame(
                seq=seq,
                phase=phase,
                ids=m.ids[order],
                md=m.desired_px[order],
                ma=m.current_px[order],
                speed=speed,
            )
        )
        st, c = states.get(seq), cmds.get(seq)
        phase = st.phase if st is not None else phase
        vx, vy = (c.vx, c.vy) if c is not None else (st.vx, st.vy) if st is not None else (0, 0)
        speed = math.hypot(vx, vy)
    return frames


def refine_frames(camera: Camera, frames: list[Frame], config: SelfCalConfig) -> CameraRefiner:
    """The refiner fed ``frames``, started from ``camera`` (the controller's phase sets)."""
    ref = CameraRefiner(camera, config, turning=TURNING, shaping=SHAPING)
    for f in frames:
        ref.observe(phase=f.phase, ids=f.ids, md=f.md, ma=f.ma, speed=f.speed)
    return ref


def refine_recording(
    path: str | Path | Sequence[str | Path], calibration: Camera | None = None
) -> RefineResult:
    """Refine the calibration of the run recorded at ``path`` (a file or a split set's
    parts). calibration: the one to start from instead of the recording's. RecordingError
    for an unreadable file or one without the messages needed, ConfigError when there is
    no calibration to start from."""
    rec = read_recording(path, decode_images=False)
    name = set_name(path)
    source = "given"
    if calibration is None:
        cal = decoded_on(rec.messages, "/camera/calibration", CalibrationMsg)
        if not cal:
            raise ConfigError(
                "the recording holds no camera/calibration message: give the calibration "
                "the run used with --calibration FILE",
                source=name,
            )
        calibration, source = cal[0].to_camera(), "the recording's camera/calibration"
    started = latest_params(((m[1], m[4]) for m in rec.messages), first=True)
    ccfg = with_changes(
        ControllerConfig(), started.get("controller", {}), "the recorded controller"
    )
    first = (Phase.ALIGN if ccfg.initial_alignment else Phase.ROTATE).value
    frames = recorded_frames(rec.messages, first)
    ref = refine_frames(calibration, frames, ccfg.selfcal)
    return RefineResult(
        recording=name,
        calibration_source=source,
        given=calibration,
        camera=ref.camera,
        summary=ref.summary,
        centre_fit=ref.summary.centre,
        centre_note=ref.summary.centre_used_note,
        frames=len(frames),
        still_turning=_still_turning(frames, ccfg.selfcal.settle_frames),
    )


def _still_turning(frames: list[Frame], settle: int) -> int:
    """How many frames turn in place as the refiner counts them: a turning phase, and no
    translation commanded over the last ``settle`` intervals (none before the first)."""
    speeds = [0.0] * settle + [f.speed for f in frames]
    return sum(
        f.phase in TURNING and max(speeds[i + 1 : i + 1 + settle]) == 0.0
        for i, f in enumerate(frames)
    )


def report_lines(r: RefineResult) -> list[str]:
    """What the refinement changed, one line per parameter (given -> refined, 1-sigma of
    the fit it stands on), what each fit did, then what cannot be observed (for people)."""
    s, g, c, fit = r.summary, r.given, r.camera, r.centre_fit
    lines = [
        f"{r.recording}: {r.frames} frames, {r.still_turning} turning in place; started "
        f"from {r.calibration_source}"
    ]
    if fit is None:
        return lines + [f"cx, cy, aspect, {s.shape_name}: not estimated: {r.why_not()}"]
    for label, a, b, sd, unit in (
        ("cx", g.cx, c.cx, fit.sigma_cx, " px"),
        ("cy", g.cy, c.cy, fit.sigma_cy, " px"),
        ("aspect", g.fx / g.fy, c.fx / c.fy, fit.sigma_aspect, " (fx / fy)"),
    ):
        lines.append(f"{label:<7} {a:.6g} -> {b:.6g}{unit}, 1-sigma {sd:.2g}")
    lines.append(
        f"  centre: {s.centre_applied} fit(s) applied, from {fit.n_tracks} tracks over "
        f"{fit.arc_deg:.0f} deg; {r.centre_note}"
    )
    sh, name = s.shape, s.shape_name
    if s.shape_applied and sh is not None:
        lines.append(f"{name:<7} {sh.prior:.6g} -> {s.shape_value:.6g}, 1-sigma {sh.sigma:.2g}")
    else:
        lines.append(f"{name:<7} {s.shape_value:.6g}, kept as given (not refined)")
    lines.append(f"  shape: {s.shape_note}")
    return lines + [UNOBSERVABLE]


__all__ = [
    "Frame",
    "RefineResult",
    "recorded_frames",
    "refine_frames",
    "refine_recording",
    "report_lines",
]
