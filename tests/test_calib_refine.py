"""``episervo calib refine``: the online refiner over a recorded run (in-process recordings
of the simulation, episervo_sim.recorded_run), its figure against the truth, and the input
it refuses."""

import math

import numpy as np
import pytest

from episervo.calib_refine import refine_recording
from episervo.camera import default_camera, load_calibration, save_calibration
from episervo.cli.main import main
from episervo.messages import CalibrationMsg, ControllerStateMsg, MatchesMsg, TwistMsg
from episervo.recording import McapRecorder
from episervo.runtime.keys import Keys
from episervo_sim.recorded_run import record_scenario
from episervo_sim.reprojection import reprojection_error
from episervo_sim.scenario import load_scenario


def _paper(seed: int, selfcal: bool = False):
    sc = load_scenario("paper").with_run(
        calib_error_pct=10.0, seed=seed, noise_px=0.3, max_time_s=60.0
    )
    return sc.with_params(["controller.selfcal.enabled=true"]) if selfcal else sc


def test_refine_on_a_10_pct_wrong_recording_is_at_least_5x_closer_to_the_truth(tmp_path, capsys):
    """Seed 3, selfcal off in the run (the controller kept its wrong calibration), 0.3 px
    noise: the reprojection error against the truth, plain and modulo the tan(elevation)
    scale, falls at least 5 times (measured: 40.2 -> 0.12 px)."""
    rec = tmp_path / "run.mcap"
    res = record_scenario(_paper(3), rec)
    out = tmp_path / "refined.toml"
    assert main(["calib", "refine", str(rec), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    for label in ("cx ", "cy ", "aspect ", "b/a ", "not observable", "1-sigma"):
        assert label in text, text
    refined = load_calibration(out)
    before = reprojection_error(res.camera, res.controller_camera)
    after = reprojection_error(res.camera, refined)
    assert before["rms_px"] > 10.0, before  # the recording's belief is 10 % off
    assert after["rms_px"] * 5 <= before["rms_px"], (before, after)
    assert after["rms_modulo_scale_px"] * 5 <= before["rms_modulo_scale_px"], (before, after)
    # the file holds what the command printed, and the recording's calibration was the start
    r = refine_recording(rec)
    assert r.given == res.controller_camera
    assert math.isclose(refined.cx, r.camera.cx, abs_tol=1e-9)


def test_offline_refine_gives_what_the_controller_estimated_online(tmp_path):
    """A run with controller.selfcal.enabled: the same refiner over the recorded frames ends
    with the camera the controller ended with, to the bit."""
    rec = tmp_path / "run.mcap"
    res = record_scenario(_paper(3, selfcal=True), rec)
    online = res.metrics["selfcal"]
    assert online["applied"] >= 1
    s = refine_recording(rec).summary
    assert (s.cx, s.cy, s.aspect, s.shape_value) == (
        online["cx"],
        online["cy"],
        online["aspect"],
        online["shape"],
    )


def _synthetic(path, *, n_points: int, turning: bool, frames: int = 60, calibration=True):
    """A recording of ``n_points`` scene points seen by the default camera: turning in
    place at 1 deg a frame (ALIGN, omega only) or translating (TRANSLATE, vx 0.1 m/s)."""
    cam, k = default_camera(), Keys("sim")
    rng = np.random.default_rng(1)
    az, el = rng.uniform(-math.pi, math.pi, n_points), rng.uniform(-0.9, 0.1, n_points)
    rec = McapRecorder(path)
    if calibration:
        rec.write(k.calibration, CalibrationMsg.from_camera(cam).encode(), 0)
    P = np.column_stack([2 * np.cos(az), 2 * np.sin(az), 2 * np.tan(el)])  # metres
    md = cam.pixel_from_direction(P)
    for seq in range(frames):
        t, th = seq / 30.0, math.radians(seq)
        if turning:  # the robot turned by th: the scene turned by -th
            c, s_ = math.cos(th), math.sin(th)
            Pa = np.column_stack([c * P[:, 0] + s_ * P[:, 1], -s_ * P[:, 0] + c * P[:, 1], P[:, 2]])
        else:  # the robot moved 3 mm a frame along x
            Pa = P - np.array([0.003 * seq, 0.0, 0.0])
        ma = cam.pixel_from_direction(Pa)
        ids = np.arange(n_points, dtype=np.int64)
        m = MatchesMsg(
            stamp=t,
            seq=seq,
            status="OK",
            reason="",
            ids=ids,
            desired_px=md,
            current_px=ma,
            quality=np.ones(n_points, np.float32),
        )
        vx, om = (0.0, 0.52) if turning else (0.1, 0.0)
        phase = "ALIGN" if turning else "TRANSLATE"
        st = ControllerStateMsg(
            stamp=t, seq=seq, phase=phase, reason="", xi=0.0, s=0.0, n_pairs=n_points,
            vx=vx, vy=0.0, omega=om,
        )  # fmt: skip
        ns = int(t * 1e9)
        rec.write(k.matches, m.encode(), ns)
        rec.write(k.cmd_vel, TwistMsg(t, seq, vx, 0.0, om).encode(), ns)
        rec.write(k.state, st.encode(), ns)
    rec.close()
    return path


def _refuses(capsys, args, out, needle: str, status: int = 1):
    out.write_text("kept\n")  # what was there before stays
    assert main(["calib", "refine", *map(str, args), "-o", str(out)]) == status
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert out.read_text() == "kept\n"
    return err


def test_a_recording_with_no_rotation_in_place_writes_nothing(tmp_path, capsys):
    rec = _synthetic(tmp_path / "straight.mcap", n_points=60, turning=False)
    err = _refuses(capsys, [rec], tmp_path / "o.toml", "no rotation in place")
    assert "cannot estimate the image centre, aspect or b/a" in err and "wrote nothing" in err


def test_too_few_tracks_writes_nothing(tmp_path, capsys):
    rec = _synthetic(tmp_path / "few.mcap", n_points=5, turning=True)
    _refuses(capsys, [rec], tmp_path / "o.toml", "5 tracks of >= 8 points (need >= 20)")
    # with enough tracks the same turn gives the centre, and a file
    rec = _synthetic(tmp_path / "many.mcap", n_points=60, turning=True)
    out = tmp_path / "many.toml"
    assert main(["calib", "refine", str(rec), "-o", str(out)]) == 0
    cam = load_calibration(out)
    assert abs(cam.cx - default_camera().cx) < 1e-6 and abs(cam.cy - default_camera().cy) < 1e-6


@pytest.mark.parametrize(
    ("content", "needle"),
    [(None, "cannot open"), (b"not a recording\n", "not an MCAP file")],
)
def test_a_missing_file_or_not_an_mcap_is_one_line(tmp_path, capsys, content, needle):
    rec = tmp_path / "x.mcap"
    if content is not None:
        rec.write_bytes(content)
    _refuses(capsys, [rec], tmp_path / "o.toml", needle)


def test_no_calibration_in_the_recording_asks_for_one(tmp_path, capsys):
    rec = _synthetic(tmp_path / "nocal.mcap", n_points=60, turning=True, calibration=False)
    _refuses(capsys, [rec], tmp_path / "o.toml", "--calibration FILE", status=2)
    cal = tmp_path / "cal.toml"
    save_calibration(default_camera(), cal)
    out = tmp_path / "o2.toml"
    assert main(["calib", "refine", str(rec), "--calibration", str(cal), "-o", str(out)]) == 0
    assert f"calib show {cal} {out}" in capsys.readouterr().out
