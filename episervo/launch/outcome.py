"""How a launch ended, once its processes have stopped: ``{run}/summary.json`` (verdict,
restarts, the nodes' status and counters), the judge's ``metrics.json`` completed with them
and with the run's frame timing, the console line and the exit status (0 converged, or DONE
without a judge; 1 not)."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

from ..control.types import Phase

if TYPE_CHECKING:
    from .launcher import Launch


def finish(la: Launch, rc: int | None, services: dict) -> int:
    """Write the summary (and complete a judge's metrics); returns the launch's exit status.
    rc: :meth:`Launch.watch`'s (None: the run ended by its controller), or the refusal or
    abort status; services: the nodes' status at the end."""
    summary = la.summary(la.monitor, services) if la.monitor else {}
    la.save("summary.json", summary)
    mp = la.run / "metrics.json"
    if rc is None and mp.exists():
        m = json.loads(mp.read_text())  # the judge's: written whole or not at all
        m.update({k: summary[k] for k in ("restarts", "services", "final_counters")})
        m["timing"] = timing_summary(m)
        wrote = la.save("metrics.json", m)  # else the judge's stays, without these
        la.out.say(judged_line(m) + (f"; wrote {mp}" if wrote else ""))
        if m.get("converged") is None:  # the judge cannot say: the controller's verdict
            return 0 if m["verdict"] == Phase.DONE.value else 1
        return 0 if m["converged"] else 1
    if rc is None:
        la.out.say(f"verdict {summary.get('verdict')}: {summary.get('reason')}")
        return 0 if summary.get("verdict") == Phase.DONE.value else 1
    return rc


def timing_summary(m: dict) -> dict:
    """The run's frame timing from the nodes' status at the end: the camera's effective rate
    (images published over the run's duration), the image age at the controller and the
    frames the tracker skipped (None where a node did not answer)."""
    sv = m.get("services", {})

    def get(name, *keys):
        d = sv.get(name, {})
        for k in keys:
            d = d.get(k) if isinstance(d, dict) else None
        return d

    images = get("camera", "counters", "published_Image")
    dur = m.get("sim_time_s") or 0.0
    return {
        "camera_rate_hz": images / dur if images and dur > 0 else None,
        "image_age_ms_p50": get("controller", "image_age_ms_p50"),
        "image_age_ms_p95": get("controller", "image_age_ms_p95"),
        "tracker_frames_skipped": get("tracker", "counters", "frames_skipped") or 0,
        "tracker_frames": get("tracker", "counters", "published_Matches"),
    }


def judged_line(m: dict) -> str:
    """The console line of a judged run's metrics: the verdict and the ground truth, against
    the scenario's goal or the taught pose, or why the judge cannot say."""
    if m.get("converged") is None:
        return f"verdict {m['verdict']}; ground truth: cannot judge ({m.get('cannot_judge')})"
    goal = " (against the taught pose)" if m.get("goal") == "taught" else ""
    return (
        f"verdict {m['verdict']}; ground truth{goal}: position error "
        f"{m['position_error_m']:.4f} m, heading error {m['heading_error_deg']:+.4f}"
        f" deg ({'converged' if m['converged'] else 'NOT converged'}"
        f"{', FALSE DONE' if m['false_done'] else ''})"
    )
