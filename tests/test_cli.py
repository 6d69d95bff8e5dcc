"""The episervo console script: smoke runs, outputs, help, and errors without tracebacks."""

import csv
import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from episervo.cli.main import main


def run_cli(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "episervo.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_simulate_writes_metrics_timeseries_and_figures(tmp_path):
    rc = main(["simulate", "--scenario", "paper", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    for key in (
        "converged",
        "position_error_m",
        "heading_error_deg",
        "final_pose",
        "steps",
        "sim_time_s",
        "wall_time_s",
        "phases",
    ):
        assert key in m
    assert m["converged"] is True and len(m["final_pose"]) == 3
    with open(tmp_path / "timeseries.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == m["steps"]
    assert set(rows[0]) >= {"t", "x", "y", "theta", "xi", "s", "omega", "vx", "vy", "phase"}
    for png in (
        "fig3_xi_vs_heading.png",
        "fig4_start.png",
        "fig4_aligned.png",
        "fig7_rotation.png",
        "fig8_feature_motion.png",
        "fig8_translation.png",
        "trajectory.png",
    ):
        data = (tmp_path / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", png
        # a real figure: a decodable image of plot size, not blank (axes, curves, text)
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
        assert img is not None and min(img.shape) >= 300, png
        assert np.count_nonzero(img < 128) > 0.002 * img.size and img.std() > 5, png


def test_simulate_nonconvergence_exit_status(tmp_path):
    rc = main(["simulate", "--out", str(tmp_path), "--max-time", "2", "--no-figures", "--quiet"])
    assert rc == 1
    assert json.loads((tmp_path / "metrics.json").read_text())["converged"] is False


def test_start_override_and_degrees(tmp_path):
    rc = main(["simulate", "--start=-2,3,30deg", "--out", str(tmp_path), "--no-figures", "--quiet"])
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert rc == 0 and m["start_pose"][:2] == [-2.0, 3.0]
    assert m["start_pose"][2] == pytest.approx(0.5235987755982988)


@pytest.mark.parametrize(
    "content,needle",
    [
        ("not = [valid", "not valid TOML"),
        ("name = 'x'\n", "[goal] with a pose"),
        ("[goal]\npose=[0,0,0]\n[start]\npose=[1,2]\n", "start.pose"),
    ],
)
@pytest.mark.multiprocess
def test_bad_scenario_file_gives_clear_error(tmp_path, content, needle):
    p = tmp_path / "bad.toml"
    p.write_text(content)
    r = run_cli("simulate", "--scenario", str(p), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert needle in r.stderr and "Traceback" not in r.stderr


@pytest.mark.multiprocess
def test_missing_scenario_file(tmp_path):
    r = run_cli("simulate", "--scenario", str(tmp_path / "nope.toml"), "--out", str(tmp_path))
    assert r.returncode == 2 and "cannot read scenario file" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("sub", ["simulate", "sweep"])
@pytest.mark.multiprocess
def test_help(sub):
    r = run_cli(sub, "--help")
    assert r.returncode == 0 and "usage: episervo " + sub in r.stdout


def test_sweep_small(tmp_path):
    rc = main(["sweep", "--starts", "3", "--workers", "1", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    s = json.loads((tmp_path / "sweep.json").read_text())
    c = s["conditions"][0]
    assert c["runs"] == 3 and len(s["runs"]) == 3
    # the rate is what the runs say, not merely a number in [0, 1]
    ok = sum(
        r["position_error_m"] <= s["spec"]["tol_position_m"]
        and abs(r["heading_error_deg"]) <= s["spec"]["tol_heading_deg"]
        for r in s["runs"]
    )
    assert c["success_rate"] == pytest.approx(ok / 3)


def test_a_negative_pose_needs_no_equals_sign(tmp_path):
    """One pose grammar everywhere: `--start -3,2,45deg` (argparse alone would take the value
    for an option)."""
    rc = main(
        [
            "simulate",
            "--start",
            "-3,2,45deg",
            "--max-time",
            "0.1",
            "--no-figures",
            "--quiet",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 1  # ran (and, in 0.1 s, did not converge)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["start_pose"] == pytest.approx([-3.0, 2.0, math.radians(45)])
    with pytest.raises(SystemExit) as e:  # two numbers: a usage error
        main(["simulate", "--start", "-3,2", "--out", str(tmp_path)])
    assert e.value.code == 2


def test_status_of_the_fleet_prints_one_row_per_robot(monkeypatch, capsys):
    """`status --all-robots`: phase, distance and rates per robot; a node alive but not
    answering is listed as SILENT."""
    import episervo_services.tools
    from episervo.cli.main import main

    fleet = {
        "r1": {
            "controller": {
                "service": "controller",
                "phase": "TRANSLATE",
                "distance_m": 1.234,
                "frames_per_s": 29.5,
            },
            "camera": {"service": "camera", "frames_per_s": 30.0},
            "tracker": {"service": "tracker", "frames_per_s": 29.6},
            "base": {"service": "base"},
        },
        "r2": {"base": {"service": "base"}, "tracker": {"alive": True, "status_error": "x"}},
    }
    monkeypatch.setattr(episervo_services.tools, "fleet_status", lambda opt, timeout=2.0: fleet)
    # an endpoint named: the fake fleet needs no launch to be discovered
    here = ["--connect", "tcp/127.0.0.1:7447"]
    assert main(["status", "--all-robots", *here]) == 0
    out = capsys.readouterr().out.splitlines()
    r1 = next(ln for ln in out if ln.startswith("r1"))
    r2 = next(ln for ln in out if ln.startswith("r2"))
    assert "TRANSLATE" in r1 and "1.234 m" in r1 and "30.0 Hz" in r1 and "29.6 Hz" in r1
    assert "SILENT: tracker" in r2 and r2.split()[1] == "-"
    monkeypatch.setattr(episervo_services.tools, "fleet_status", lambda opt, timeout=2.0: {})
    assert main(["status", "--all-robots", *here]) == 1
    assert "no episervo robot alive" in capsys.readouterr().out
