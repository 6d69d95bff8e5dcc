"""The live view: a Foxglove WebSocket protocol client receives and decodes every channel of
`episervo view` during a lockstep run of the paper scenario."""

import threading
from pathlib import Path

import pytest

from conftest import free_endpoint, router, wait_for
from episervo.errors import ConfigError
from episervo.launch import launch
from episervo.runtime import ZenohOptions
from foxglove_client import FoxgloveClient
from episervo_services.viewer import TYPED, ViewerNode

pytestmark = pytest.mark.multiprocess

ROOT = Path(__file__).resolve().parents[1]
PLOTS = ("controller", "tracker", "command", "odometry")


def paired_of(got: dict) -> list:
    """The annotations that hold features (a tracker frame with pairs)."""
    return [a for a in got["/sim/camera/annotations"] if a.points]


@pytest.mark.slow
def test_a_protocol_client_receives_and_decodes_every_live_channel(tmp_path):
    ep = free_endpoint()
    stop = threading.Event()
    result: list[int] = []
    with router(ep):
        with ViewerNode(ZenohOptions(connect=(ep,), robot="sim"), port=0, rate_hz=15) as view:
            assert view.port > 0
            with FoxgloveClient(f"ws://127.0.0.1:{view.port}") as client:
                run = threading.Thread(
                    target=lambda: result.append(
                        launch(
                            str(ROOT / "deploy" / "sim.toml"),
                            out=str(tmp_path / "run"),
                            quiet=True,
                            stop=stop,
                            connect=ep,
                        )
                    ),
                    daemon=True,
                )
                run.start()
                topics = {f"/sim/{t}" for t in (*TYPED, *PLOTS)}

                def epipoles_drawn() -> bool:
                    """Every channel decoded, and the epipoles drawn once the controller
                    says the views are aligned (TRANSLATE)."""
                    got = client.snapshot()
                    if not topics <= set(got):
                        return False
                    aligned = any(c["phase"] == "TRANSLATE" for c in got["/sim/controller"])
                    ann = got["/sim/camera/annotations"]
                    return aligned and any(len(a.circles) == 2 for a in ann)

                try:
                    ok = wait_for(epipoles_drawn, 240, poll=0.2)
                    got = client.snapshot()
                    phases = {c["phase"] for c in got.get("/sim/controller", [])}
                    circles = {len(a.circles) for a in got.get("/sim/camera/annotations", [])}
                    assert ok, (
                        f"missing {sorted(topics - set(got))}; phases seen {sorted(phases)}; "
                        f"circles per annotation {sorted(circles)}; errors {client.errors}; "
                        f"launch result {result}"
                    )
                    # a client that comes late still gets the desired image (sent again to
                    # new subscribers) and the scene (once a second)
                    with FoxgloveClient(f"ws://127.0.0.1:{view.port}") as late:

                        def late_has_all() -> bool:
                            g = late.snapshot()
                            return "/sim/tracker/desired" in g and "/sim/scene" in g

                        assert wait_for(late_has_all, 30, poll=0.2), sorted(late.snapshot())
                finally:
                    stop.set()
                    run.join(120)
    assert not client.errors, client.errors
    assert client.server_info and client.server_info["name"] == "episervo sim"
    # each channel as advertised: the SDK's protobuf schemas, JSON for the plots
    for name, cls in TYPED.items():
        ch = client.channels[f"/sim/{name}"]
        assert ch["encoding"] == "protobuf" and ch["schemaName"] == cls.get_schema().name
    for name in PLOTS:
        assert client.channels[f"/sim/{name}"]["encoding"] == "json"
    img = got["/sim/camera/image"][-1]
    assert img.format == "jpeg" and img.data[:2] == b"\xff\xd8" and img.frame_id == "sim/camera"
    assert got["/sim/tracker/desired"][-1].data[:2] == b"\xff\xd8"
    ann = [a for a in got["/sim/camera/annotations"] if len(a.circles) == 2][-1]
    kinds = {p.type for p in ann.points}
    # features (points), pair lines (line list) and bi-conics (line strips)
    assert len(kinds) == 3 and sum(len(p.points) > 10 for p in ann.points) >= 3
    tf = got["/sim/tf"][-1]
    assert [t.child_frame_id for t in tf.transforms] == ["sim/base_link", "sim/camera"]
    scene = got["/sim/scene"][-1]
    ids = {e.id for e in scene.entities}
    assert {"sim/robot", "sim/path", "sim/true_path"} <= ids
    c = got["/sim/controller"][-1]
    assert c["phase"] in ("ROTATE", "DISAMBIGUATE", "TRANSLATE", "DONE") and c["xi"] is not None
    assert got["/sim/tracker"][-1]["status"] in ("OK", "DEGRADED")
    # each image went out with the annotations of its own tracker frame (same stamp)
    # (the client keeps the last 50 of each: compare within the images it still has)
    stamps = {(i.timestamp.seconds, i.timestamp.nanos) for i in got["/sim/camera/image"]}
    ann = [(a.points[0].timestamp.seconds, a.points[0].timestamp.nanos) for a in paired_of(got)]
    ann = [t for t in ann if t >= min(stamps)]
    assert ann and all(t in stamps for t in ann), (sorted(ann)[:3], sorted(stamps)[:3])
    assert view.counters.snapshot().get("sent_images", 0) > 0


def test_a_taken_viewer_port_is_refused_with_its_number():
    import socket

    ep = free_endpoint()
    with socket.socket() as s, router(ep):
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ConfigError, match=f"127.0.0.1:{port}"):
            with ViewerNode(ZenohOptions(connect=(ep,), robot="sim"), port=port):
                pass
