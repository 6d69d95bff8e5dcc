"""Multi-process runs over a loopback Zenoh router (separate OS processes per service)."""

import json
import socket
from pathlib import Path

import numpy as np
import pytest

from services.launcher import launch

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch_file(tmp_path: Path, name: str = "sim.toml", **replace) -> Path:
    text = (ROOT / "deploy" / "sim.toml").read_text()
    port = free_port()
    text = text.replace("7447", str(port))
    for a, b in replace.items():
        text = text.replace(a, b)
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def in_process_rendered():
    from sim.runner import run_scenario
    from sim.scenario import load_scenario

    return run_scenario(load_scenario("paper").with_run(features="rendered")).metrics


@pytest.mark.slow
def test_lockstep_over_zenoh_reproduces_the_in_process_run(tmp_path, in_process_rendered):
    finals = []
    for i in range(2):
        out = tmp_path / f"run{i}"
        rc = launch(str(launch_file(tmp_path, f"l{i}.toml")), out=str(out), quiet=True)
        m = json.loads((out / "metrics.json").read_text())
        assert rc == 0 and m["converged"], m["reason"]
        finals.append(np.array(m["final_pose"]))
        assert m["steps"] == in_process_rendered["steps"]
        for svc in ("base", "camera", "tracker", "controller"):
            assert (out / f"{svc}.log").exists()
    np.testing.assert_allclose(finals[0], in_process_rendered["final_pose"], atol=1e-9, rtol=0)
    assert np.array_equal(finals[0], finals[1])          # two lockstep runs are identical
