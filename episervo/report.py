"""``episervo report``: the paper-style figures and a run summary from a recording alone."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .biconic import auto_epipolar
from .frames import wrap_angle
from .control import Phase, phase_durations
from .messages import (
    BY_SCHEMA,
    CalibrationMsg,
    ControllerStateMsg,
    ImageMsg,
    MatchesMsg,
    MessageError,
    PoseMsg,
    TwistMsg,
    decode,
)
from .recording import ReadResult, iter_recording
from .recording.parts import set_name


_FRAME_KINDS = {
    ImageMsg.SCHEMA: ("img", ImageMsg),
    MatchesMsg.SCHEMA: ("match", MatchesMsg),
    TwistMsg.SCHEMA: ("cmd", TwistMsg),
    ControllerStateMsg.SCHEMA: ("state", ControllerStateMsg),
}


def frame_event(key: str, schema: str, log_t: int, data: bytes) -> tuple | None:
    """(kind, seq, log_t, compute_ms) of a camera image, matches, command or controller state
    of a frame (seq >= 0); None for anything else. Small: a stream keeps these, not images."""
    kind = _FRAME_KINDS.get(schema)
    if kind is None or (kind[0] == "img" and not key.endswith("/camera/image")):
        return None
    try:
        m = decode(data, kind[1])
    except MessageError:
        return None
    if m.seq < 0:
        return None
    return kind[0], m.seq, log_t, getattr(m, "compute_ms", None)


def frame_latencies(messages) -> dict[str, np.ndarray]:
    """Per frame (``seq``) seen as image, matches and command in a recording: the stage
    latencies in ms from the recorder's receive times (one clock, so valid across hosts and in
    lockstep), and the compute each service reported (``compute_ms``; NaN when absent).

    messages: (key, schema, log_time, publish_time, payload) records.
    Keys: seq, t (s from the first frame), tracker_ms (image -> matches), controller_ms
    (matches -> command), total_ms, tracker_compute_ms, controller_compute_ms."""
    events = (frame_event(k, s, t, d) for k, s, t, _, d in messages)
    return latencies_of(e for e in events if e is not None)


def latencies_of(events) -> dict[str, np.ndarray]:
    """:func:`frame_latencies` from :func:`frame_event` tuples."""
    first: dict[str, dict[int, float]] = {"img": {}, "match": {}, "cmd": {}}
    compute: dict[str, dict[int, float]] = {"match": {}, "state": {}}
    for kind, seq, log_t, cm in events:
        if kind in first:
            first[kind].setdefault(seq, log_t / 1e6)  # a lockstep retry: keep the first
        if kind in compute and cm is not None:
            compute[kind].setdefault(seq, cm)
    seqs = sorted(set(first["img"]) & set(first["match"]) & set(first["cmd"]))
    img = np.array([first["img"][k] for k in seqs])
    mat = np.array([first["match"][k] for k in seqs])
    cmd = np.array([first["cmd"][k] for k in seqs])
    return {
        "seq": np.array(seqs, dtype=int),
        "t": (img - img[0]) / 1e3 if seqs else img,
        "tracker_ms": mat - img,
        "controller_ms": cmd - mat,
        "total_ms": cmd - img,
        "tracker_compute_ms": np.array([compute["match"].get(k, np.nan) for k in seqs]),
        "controller_compute_ms": np.array([compute["state"].get(k, np.nan) for k in seqs]),
    }


def _percentiles(a: np.ndarray) -> dict:
    a = a[np.isfinite(a)]
    return (
        {"p50": round(float(np.percentile(a, 50)), 3), "p99": round(float(np.percentile(a, 99)), 3)}
        if len(a)
        else {}
    )


@dataclass(kw_only=True)
class RunSeries:
    """What the first pass over a recording keeps (no images): the controller's states and
    the ground-truth poses (sorted by stamp), the calibrations, each frame's timing events
    (:func:`frame_event` tuples), the first frame with matches, the message count, the
    schemas not known, and the reader's status (completeness, why not)."""

    states: list[ControllerStateMsg] = field(default_factory=list)
    poses: list[PoseMsg] = field(default_factory=list)
    calib: list[CalibrationMsg] = field(default_factory=list)
    events: list[tuple] = field(default_factory=list)
    first_match: int | None = None
    messages: int = 0
    unknown: set[str] = field(default_factory=set)
    status: ReadResult = field(default_factory=ReadResult)


#: the messages the first pass decodes, by schema name
_SERIES_KINDS = {
    ControllerStateMsg.SCHEMA: ControllerStateMsg,
    PoseMsg.SCHEMA: PoseMsg,
    CalibrationMsg.SCHEMA: CalibrationMsg,
}


def read_series(path: str | Path | Sequence[str | Path]) -> RunSeries:
    """The first pass: the recording read as a stream into its per-topic series."""
    run = RunSeries()
    lists = {ControllerStateMsg: run.states, PoseMsg: run.poses, CalibrationMsg: run.calib}
    for key, schema, log_t, _, data in iter_recording(path, status=run.status):
        run.messages += 1
        if schema and schema not in BY_SCHEMA:
            run.unknown.add(schema)
        ev = frame_event(key, schema, log_t, data)
        if ev is not None:
            run.events.append(ev)
            if ev[0] == "match":
                run.first_match = ev[1] if run.first_match is None else min(run.first_match, ev[1])
        cls = _SERIES_KINDS.get(schema)
        if cls is None:
            continue
        try:
            m = decode(data, cls)
        except MessageError:
            continue
        lists[cls].append(m)
    run.states.sort(key=lambda m: m.stamp)
    run.poses.sort(key=lambda m: m.stamp)
    return run


@dataclass(kw_only=True)
class StateCurves:
    """The controller's states as curves over t (s from the first state): phase, the
    commands (omega rad/s, vx, vy m/s), the measures xi and s (px), the ground-truth heading
    error (deg; None without poses) and distance to the goal (m; None without poses), and
    the phase changes (t, phase, reason)."""

    t: np.ndarray
    phase: np.ndarray
    omega: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    xi: np.ndarray
    s: np.ndarray
    heading_deg: np.ndarray | None
    distance_m: np.ndarray | None
    changes: list[tuple]


def state_curves(run: RunSeries, goal) -> StateCurves | None:
    """The states' curves, the poses interpolated at their times; None without states."""
    states, poses = run.states, run.poses
    if not states:
        return None
    t0 = states[0].stamp
    t = np.array([s.stamp - t0 for s in states])
    phase = np.array([s.phase for s in states])
    changes = [(t[0], phase[0], states[0].reason)]
    for i in range(1, len(states)):
        if phase[i] != phase[i - 1]:
            changes.append((t[i], phase[i], states[i].reason))
    heading = dist = None
    if poses:
        pt = np.array([p.stamp - t0 for p in poses])
        th = np.interp(t, pt, np.unwrap([p.theta for p in poses]))
        heading = np.degrees(wrap_angle(th - goal[2]))
        px_, py_ = (
            np.interp(t, pt, [p.x for p in poses]),
            np.interp(t, pt, [p.y for p in poses]),
        )
        dist = np.hypot(px_ - goal[0], py_ - goal[1])
    return StateCurves(
        t=t,
        phase=phase,
        omega=np.array([s.omega for s in states]),
        vx=np.array([s.vx for s in states]),
        vy=np.array([s.vy for s in states]),
        xi=np.array([s.xi for s in states]),
        s=np.array([s.s for s in states]),
        heading_deg=heading,
        distance_m=dist,
        changes=changes,
    )


def pose_phases(run: RunSeries) -> np.ndarray:
    """The controller's phase at each pose (the first state at or after it; "?" without
    states)."""
    states, poses = run.states, run.poses
    if not states:
        return np.array(["?"] * len(poses))
    st_t = np.array([s.stamp for s in states])
    idx = np.clip(np.searchsorted(st_t, [p.stamp for p in poses]), 0, len(states) - 1)
    return np.array([states[i].phase for i in idx])


#: the latency series the summary gives percentiles of
_LATENCY_KEYS = (
    "total_ms",
    "tracker_ms",
    "controller_ms",
    "tracker_compute_ms",
    "controller_compute_ms",
)


def summarise(path, run: RunSeries, curves: StateCurves | None, lat: dict, goal) -> dict:
    """The run summary (without its list of figures): the recording, the result and each
    phase's duration, the ground-truth final error, the latency percentiles."""
    summary: dict = {
        "recording": set_name(path),
        "complete_file": run.status.complete,
        "truncated": run.status.truncated_reason,
        "messages": run.messages,
        "unknown_schemas": sorted(run.unknown),
    }
    if curves is not None:
        summary.update(
            final_phase=str(curves.phase[-1]),
            final_reason=run.states[-1].reason,
            phases=phase_durations(curves.changes, curves.t[-1], ndigits=4),
            phase_changes=[
                {"t": round(float(a), 4), "phase": str(b), "reason": c}
                for a, b, c in curves.changes
            ],
        )
    if run.poses:
        final = run.poses[-1]
        summary.update(
            final_pose=[final.x, final.y, final.theta],
            goal_pose=list(goal),
            position_error_m=math.hypot(final.x - goal[0], final.y - goal[1]),
            heading_error_deg=math.degrees(wrap_angle(final.theta - goal[2])),
        )
    if len(lat["seq"]):
        summary["latency_ms"] = {
            k[:-3]: _percentiles(lat[k]) | {"frames": int(len(lat["seq"]))} for k in _LATENCY_KEYS
        }
    return summary


def drawn_frames(run: RunSeries) -> list[tuple[str, int]]:
    """The frames whose pairs are drawn: ("start", the first with matches) and ("aligned",
    the first the controller disambiguated at), when the recording has them."""
    frames = []
    if run.first_match is not None:
        frames.append(("start", run.first_match))
    aligned = next((s.seq for s in run.states if s.phase == Phase.DISAMBIGUATE.value), None)
    if aligned is not None:
        frames.append(("aligned", aligned))
    return frames


def read_frames(path, wanted: set[int]) -> tuple[dict[int, MatchesMsg], dict[int, ImageMsg]]:
    """The second pass: the matches and camera images of the frames ``wanted`` (by seq; the
    first of each, a lockstep retry passed over)."""
    matches: dict[int, MatchesMsg] = {}
    images: dict[int, ImageMsg] = {}
    for key, schema, _, _, data in iter_recording(path) if wanted else ():
        try:
            if schema == MatchesMsg.SCHEMA:
                m = decode(data, MatchesMsg)
                if m.seq in wanted:
                    matches.setdefault(m.seq, m)
            elif schema == ImageMsg.SCHEMA and key.endswith("/camera/image"):
                i = decode(data, ImageMsg)
                if i.seq in wanted:
                    images.setdefault(i.seq, i)
        except MessageError:
            continue
    return matches, images


def _plot_states(plots, curves: StateCurves, out: Path) -> list[Path]:
    """Figures 7 (rotation) and 8 (translation) of the paper."""
    heading = curves.heading_deg if curves.heading_deg is not None else np.zeros_like(curves.t)
    return [
        plots.plot_rotation(
            curves.t, curves.omega, curves.xi, heading, curves.phase, out / "fig7_rotation.png"
        ),
        plots.plot_translation(
            curves.t,
            curves.vx,
            curves.vy,
            curves.s,
            curves.distance_m,
            curves.phase,
            out / "fig8_translation.png",
        ),
    ]


def _plot_trajectory(plots, run: RunSeries, goal, out: Path) -> Path:
    x = np.array([p.x for p in run.poses])
    y = np.array([p.y for p in run.poses])
    th = np.array([p.theta for p in run.poses])
    return plots.plot_trajectory(
        x, y, th, pose_phases(run), goal, out / "trajectory.png", title="trajectory (ground truth)"
    )


def _plot_frames(plots, path, run: RunSeries, out: Path) -> list[Path]:
    """Figure 4 of the paper for each drawn frame: its pairs over its image, and for the
    aligned frame the common epipolar line."""
    cam = run.calib[-1].to_camera()
    frames = drawn_frames(run)
    matches, images = read_frames(path, {q for _, q in frames})
    files = []
    for label, seq in [(label, q) for label, q in frames if q in matches]:
        m = matches[seq]
        if len(m.ids) < 3:
            continue
        img = images[seq].to_array() if seq in images else None
        l = None
        if label == "aligned":
            xd, xa = cam.back_project(m.desired_px), cam.back_project(m.current_px)
            ok = np.isfinite(xd[:, 0]) & np.isfinite(xa[:, 0])
            if ok.sum() >= 3:
                l = auto_epipolar(xd[ok], xa[ok]).l
        files.append(
            plots.plot_image_features(
                cam,
                m.desired_px,
                [m.current_px],
                out / f"fig4_{label}.png",
                l=l,
                image=img,
                title=f"{label} (frame {seq}): {len(m.ids)} pairs",
            )
        )
    return files


def draw_figures(path, run: RunSeries, curves, lat: dict, goal, out: Path) -> list[Path]:
    """Every figure the recording has the messages for, in the summary's order."""
    from . import plots

    files = []
    if curves is not None:
        files += _plot_states(plots, curves, out)
    if run.poses:
        files.append(_plot_trajectory(plots, run, goal, out))
    if run.calib:
        files += _plot_frames(plots, path, run, out)
    if len(lat["seq"]):
        files.append(plots.plot_latency(lat, out / "latency.png"))
    return files


def write_summary(summary: dict, out: Path) -> None:
    """summary.json and summary.md in ``out``."""
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    (out / "summary.md").write_text(_markdown(summary))


def report(path: str | Path | Sequence[str | Path], out: str | Path, goal=(0.0, 0.0, 0.0)) -> dict:
    """Write figures (PNG), summary.json and summary.md to ``out``; returns the summary.

    The recording is read as a stream, twice: once for the states, poses, calibration and
    timings (:func:`read_series`), once more for the pairs and images of the two frames
    drawn (:func:`read_frames`), so memory does not grow with the file."""
    run = read_series(path)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    curves = state_curves(run, goal)
    lat = latencies_of(run.events)
    summary = summarise(path, run, curves, lat, goal)
    summary["figures"] = [p.name for p in draw_figures(path, run, curves, lat, goal, out)]
    write_summary(summary, out)
    return summary


def _markdown(s: dict) -> str:
    lines = [f"# Run report: `{s['recording']}`", ""]
    if not s["complete_file"]:
        lines += [f"**Incomplete recording**: {s['truncated']}", ""]
    lines += [f"- messages: {s['messages']}"]
    if "final_phase" in s:
        lines += [f"- result: **{s['final_phase']}** ({s['final_reason']})"]
    if "position_error_m" in s:
        lines += [
            f"- final error (ground truth): {s['position_error_m']:.4f} m, "
            f"{s['heading_error_deg']:+.4f} deg"
        ]
    if s.get("phases"):
        lines += ["", "| phase | duration s |", "|---|---|"]
        lines += [f"| {k} | {v:.2f} |" for k, v in s["phases"].items()]
    if s.get("latency_ms"):
        lines += ["", "| latency, ms (recorder clock) | p50 | p99 |", "|---|---|---|"]
        names = {
            "total": "image -> command",
            "tracker": "image -> matches",
            "controller": "matches -> command",
            "tracker_compute": "tracker step",
            "controller_compute": "controller step",
        }
        lines += [
            f"| {names[k]} | {v['p50']:.2f} | {v['p99']:.2f} |"
            for k, v in s["latency_ms"].items()
            if "p50" in v
        ]
    lines += ["", "Figures: " + ", ".join(s.get("figures", []))]
    return "\n".join(lines) + "\n"
