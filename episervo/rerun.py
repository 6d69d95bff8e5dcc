"""``episervo rerun``: feed a recorded camera stream to a fresh tracker and controller, in
lockstep (one step per recorded frame), and compare their commands with the recorded ones.

Needs the recording's calibration, desired image (``tracker/desired``, published by the
tracker service) and camera images. The tracker and controller start with the parameters
the recording says they started with (docs/parameters.md; a change made while it ran is not
replayed), else the defaults. With the same code and parameters the commands are identical;
with others (``--controller paper``, ``--max-pairs``) the differences are reported and
plotted side by side.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .control import ControllerConfig, EpipolarController
from .errors import EpiservoError
from .messages import CalibrationMsg, ImageMsg, TwistMsg
from .params import with_changes
from .recording import decoded_on, read_recording
from .recording.params import latest_params
from .recording.parts import set_name
from .tracking import PanoramicTracker, TrackerConfig


def rerun(
    path: str | Path | Sequence[str | Path],
    controller: str | None = None,
    dt: float = 1 / 30,
    seed: int = 0,
    out: str | Path | None = None,
    max_pairs: int | None = None,
) -> dict:
    """controller: a preset ("default", "paper") instead of the recorded parameters (None:
    those the recording states, else the default preset). max_pairs: the tracker's cap
    instead of the recorded one (None: as recorded, else the default)."""
    rec = read_recording(path)
    started = latest_params(((m[1], m[4]) for m in rec.messages), first=True)
    cal = decoded_on(rec.messages, "/camera/calibration", CalibrationMsg)
    desired = decoded_on(rec.messages, "/tracker/desired", ImageMsg)
    images = decoded_on(rec.messages, "/camera/image", ImageMsg)
    cmds = decoded_on(rec.messages, "/base/cmd_vel", TwistMsg)
    for what, lst in (("calibration", cal), ("tracker/desired", desired), ("camera/image", images)):
        if not lst:
            raise EpiservoError(
                f"{set_name(path)}: the recording has no {what} messages; a re-run "
                f"needs calibration, desired image and camera images"
            )
    cam = cal[0].to_camera()
    tcfg = with_changes(TrackerConfig(), started.get("tracker", {}), "the recorded tracker")
    if max_pairs is not None:
        tcfg = with_changes(tcfg, {"max_pairs": max_pairs}, "--max-pairs")
    trk = PanoramicTracker(cam, desired[0].to_array(), tcfg, seed=seed)
    if controller is None:
        recorded_ctrl = started.get("controller")
        controller = "recorded" if recorded_ctrl else "default"
        ccfg = with_changes(ControllerConfig(), recorded_ctrl or {}, "the recorded controller")
    else:
        ccfg = ControllerConfig.preset(controller)
    ctrl = EpipolarController(cam, ccfg)
    recorded: dict[int, TwistMsg] = {}
    for c in cmds:
        recorded.setdefault(c.seq, c)  # lockstep retries repeat a seq: first wins
    frames: dict[int, ImageMsg] = {}
    for im in images:
        frames.setdefault(im.seq, im)
    rows = []
    for seq in sorted(frames):
        m = trk.step(frames[seq].to_array())
        order = np.argsort(m.ids, kind="stable")
        cmd = ctrl.step(m.desired_px[order], m.current_px[order], dt, ids=m.ids[order])
        r = recorded.get(seq)
        rows.append(
            (
                seq,
                cmd.vx,
                cmd.vy,
                cmd.omega,
                *((r.vx, r.vy, r.omega) if r else (np.nan,) * 3),
                ctrl.state.phase.value,
            )
        )
    a = np.array([r[1:7] for r in rows], dtype=float)
    both = np.isfinite(a[:, 3])
    diff = np.abs(a[both, :3] - a[both, 3:6])
    res = {
        "recording": set_name(path),
        "controller": controller,
        "frames": len(rows),
        "compared": int(both.sum()),
        # frames with no recorded command (a pipelined run's last frames, rendered while
        # the launch stopped; a lost command): their seqs, the first 50
        "not_compared": [int(rows[i][0]) for i in np.flatnonzero(~both)[:50]],
        "identical": int(np.count_nonzero(np.all(diff == 0, axis=1))),
        "max_abs_diff": float(diff.max()) if diff.size else 0.0,
        "final_phase": rows[-1][7] if rows else None,
    }
    if out:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "rerun.json").write_text(json.dumps(res, indent=2) + "\n")
        _plot(a, [r[0] for r in rows], out / "rerun_commands.png", controller)
        res["figure"] = str(out / "rerun_commands.png")
    return res


def _plot(a: np.ndarray, seq, path: Path, controller: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for i, name in enumerate(("vx [m/s]", "vy [m/s]", "omega [rad/s]")):
        axs[i].plot(seq, a[:, 3 + i], label="recorded", lw=2, alpha=0.6)
        axs[i].plot(seq, a[:, i], "--", label=f"re-run ({controller})", lw=1)
        axs[i].set_ylabel(name)
        axs[i].grid(True, alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("frame (seq)")
    axs[0].set_title("recorded commands vs re-run on the recorded images")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
