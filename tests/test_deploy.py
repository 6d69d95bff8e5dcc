"""Secure deployments (`episervo deploy init`): the files, and the rights of each role checked
over a real router that runs from nothing but those files."""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from conftest import as_role, listening, make_deployment, status_of, wait_for

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------- the files
def test_deploy_init_writes_certificates_configs_and_a_launch_file(tmp_path):
    import zenoh
    from cryptography import x509

    from episervo.cli.main import main
    from episervo.deploy.pki import cn_of
    from episervo.errors import ConfigError
    from episervo.launch.spec import load_launch, zenoh_config_of

    d = tmp_path / "dep"
    assert main(["deploy", "init", str(d), "--robot", "r7", "--sim", "--host", "10.1.2.3"]) == 0
    ca = x509.load_pem_x509_certificate((d / "ca" / "ca.pem").read_bytes())
    roles = ["router", "controller", "camera", "base", "tracker", "operator", "recorder"]
    for role in roles + ["viewer", "judge"]:
        cert = x509.load_pem_x509_certificate((d / "certs" / f"{role}.pem").read_bytes())
        cert.verify_directly_issued_by(ca)  # raises when not signed by this CA
        assert cn_of(cert) == f"{role}.r7.episervo"
        assert (d / "certs" / f"{role}.key").stat().st_mode & 0o077 == 0, role
    assert (d / "ca" / "ca.key").stat().st_mode & 0o077 == 0
    router = x509.load_pem_x509_certificate((d / "certs" / "router.pem").read_bytes())
    san = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(a) for a in san.get_values_for_type(x509.IPAddress)} >= {"127.0.0.1", "10.1.2.3"}
    # every config is valid for Zenoh; the people's configs hold absolute paths only
    for f in d.rglob("*.json5"):
        zenoh.Config.from_file(str(f))
    for who in ("operator", "viewer"):
        text = (d / "clients" / f"{who}.json5").read_text()
        conf = json.loads("\n".join(ln for ln in text.splitlines() if not ln.startswith("//")))
        tls = conf["transport"]["link"]["tls"]
        assert conf["mode"] == "client" and conf["listen"]["endpoints"] == []
        paths = [v for k, v in tls.items() if k.endswith(("_key", "_certificate"))]
        assert len(paths) == 3 and all(Path(v).is_absolute() and Path(v).is_file() for v in paths)
        assert conf["connect"]["endpoints"] == ["tls/10.1.2.3:7447", "tls/127.0.0.1:7447"]
    router_conf = json.loads(
        "\n".join(
            ln for ln in (d / "zenoh" / "router.json5").read_text().splitlines() if "//" not in ln
        )
    )
    acl = router_conf["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    puts = {
        r["id"]: r["key_exprs"] for r in acl["rules"] if r["messages"] == ["put"]
    }  # who may publish what
    assert puts["controller-put"] == ["episervo/r7/base/cmd_vel", "episervo/r7/controller/state"]
    assert puts["operator-put"] == ["episervo/r7/base/estop/release", "episervo/r7/tracker/teach"]
    assert puts["engage-estop"] == ["episervo/r7/base/estop/engage"]
    assert "viewer-put" not in puts and "recorder-put" not in puts
    assert router_conf["listen"]["endpoints"] == ["tls/127.0.0.1:7447", "tls/10.1.2.3:7447"]
    # the launch file runs from these files: each node gets its own config
    spec = load_launch(d / "launch.toml")
    assert spec.robot == "r7" and spec.connect == "tls/127.0.0.1:7447"
    for p in spec.processes:
        if p.role.value != "setup":
            assert zenoh_config_of(spec, p.name) == str(d / "zenoh" / f"{p.name}.json5"), p.name
    assert zenoh_config_of(spec, "launch") == str(d / "zenoh" / "launch.json5")
    # a deployment in use is not replaced by accident
    with pytest.raises(ConfigError, match="--force"):
        from episervo.deploy import init_deployment

        init_deployment(d, "r7")
    assert main(["deploy", "init", str(d), "--robot", "r/7"]) == 2


# ---------------------------------------------------------------------------- the rights
class Processes:
    """Node processes started from a deployment's files; stopped (and reaped) at exit."""

    def __init__(self, dep, run: Path):
        self.dep, self.run, self.procs = dep, run, {}
        run.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, module: str, *args: str) -> subprocess.Popen:
        cmd = [sys.executable, "-m", module, *args, "--config", str(self.dep.node_config(name))]
        if name != "router":
            cmd += ["--robot", self.dep.robot]
        env = dict(os.environ, PYTHONPATH=str(ROOT), EPISERVO_RUN_DIR=str(self.run))
        log = open(self.run / f"{name}.log", "wb")
        self.procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
        log.close()
        return self.procs[name]

    def log(self, name: str) -> str:
        return (self.run / f"{name}.log").read_text(errors="replace")[-3000:]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for name in reversed(list(self.procs)):
            p = self.procs[name]
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)


@pytest.mark.slow
@pytest.mark.multiprocess
def test_each_role_may_do_only_what_it_is_for(tmp_path):
    """Over the deployment's own router: no certificate, no connection; a viewer's and a
    tracker's Twists move the robot 0 mm and never reach the base, nor a viewer's teleop
    Twists, while the teleop role's drive it; a viewer cannot release
    the e-stop, teach, or replace the calibration; no node listens on any socket."""
    import msgspec

    from episervo.errors import RouterUnreachable
    from episervo.launch.isolation import tcp_host_port, wait_listening
    from episervo.messages import (
        CalibrationMsg,
        EstopMsg,
        ImageMsg,
        OdometryMsg,
        PoseMsg,
        TeachMsg,
        TwistMsg,
    )
    from episervo.runtime import ZenohOptions
    from episervo_services.tools import estop, teach

    dep = make_deployment(tmp_path)
    other = make_deployment(tmp_path, robot="other")  # a CA this router does not trust
    op = ZenohOptions(connect=(), config=str(dep.client("operator")), robot=dep.robot)
    viewer_opt = ZenohOptions(connect=(), config=str(dep.client("viewer")), robot=dep.robot)
    host, port = tcp_host_port(dep.endpoints[0])
    with Processes(dep, tmp_path / "run") as ps:
        router = ps.start("router", "episervo_services.router")
        assert wait_listening(host, port, 30, lambda: router.poll() is None), ps.log("router")
        ps.start("base", "episervo_services.base", "--clock", "realtime", "--scenario", "paper")
        ps.start("camera", "episervo_services.camera", "--clock", "realtime", "--rate", "10")
        ps.start("tracker", "episervo_services.tracker")  # no desired image: waits to be taught

        # -- no certificate, or one of another CA: the router refuses the connection
        nocert = tmp_path / "nocert.json5"
        conf = json.loads(
            "\n".join(ln for ln in dep.client("viewer").read_text().splitlines() if "//" not in ln)
        )
        tls = conf["transport"]["link"]["tls"]
        del tls["connect_private_key"], tls["connect_certificate"]
        conf["connect"]["timeout_ms"] = 2000
        nocert.write_text(json.dumps(conf))
        foreign = tmp_path / "foreign.json5"
        fconf = json.loads(
            "\n".join(
                ln for ln in other.client("operator").read_text().splitlines() if "//" not in ln
            )
        )
        fconf["connect"] = {"endpoints": [dep.endpoints[0]], "timeout_ms": 2000}
        fconf["transport"]["link"]["tls"]["root_ca_certificate"] = str(dep.root / "ca" / "ca.pem")
        foreign.write_text(json.dumps(fconf))
        for bad in (nocert, foreign):
            with pytest.raises(RouterUnreachable):
                with as_role(dep, bad):
                    pass

        lock = threading.Lock()
        odom, poses, desired = [], [], []
        with (
            as_role(dep, dep.client("viewer"), "viewer") as viewer,
            as_role(dep, dep.node_config("tracker"), "rogue-tracker") as rogue_tracker,
            as_role(dep, dep.node_config("controller"), "controller-role") as ctl,
            as_role(dep, dep.client("teleop"), "teleop-person") as person,
        ):

            def keep(into):
                def cb(m):
                    with lock:
                        into.append(m)

                return cb

            viewer.subscribe(viewer.keys.odom, OdometryMsg, keep(odom))
            viewer.subscribe(viewer.keys.pose, PoseMsg, keep(poses))
            viewer.subscribe(viewer.keys.desired, ImageMsg, keep(desired))
            assert wait_for(lambda: len(odom) > 3 and len(poses) > 3, 60), ps.log("base")
            assert wait_for(
                lambda: status_of(viewer, "tracker").get("counters", {}).get("received_Image"),
                60,
            ), ps.log("tracker")

            def per_odometry(pub, msg, n):
                """Publish ``msg`` n times, one per odometry message of the base."""
                for k in range(n):
                    with lock:
                        seen = len(odom)
                    assert wait_for(lambda: len(odom) > seen, 5)
                    pub.put(msg)

            # -- the viewer's and the tracker's Twists: refused at the router
            with lock:
                p0 = poses[-1]
            rogue = TwistMsg(0.0, -1, 0.5, 0.3, 0.2)
            per_odometry(viewer.publisher(viewer.keys.cmd_vel, block=True), rogue, 50)
            per_odometry(rogue_tracker.publisher(rogue_tracker.keys.cmd_vel, block=True), rogue, 50)
            with lock:
                p1 = poses[-1]
            moved_mm = 1000 * max(abs(p1.x - p0.x), abs(p1.y - p0.y))
            # -- the controller's: obeyed (the check above could fail)
            per_odometry(
                ctl.publisher(ctl.keys.cmd_vel, block=True), TwistMsg(0.0, -1, 0.3, 0, 0), 20
            )
            assert wait_for(
                lambda: status_of(viewer, "base")["counters"].get("received_Twist", 0) >= 20, 10
            )
            base = status_of(viewer, "base")["counters"]
            assert moved_mm == 0.0, moved_mm
            assert base["received_Twist"] == 20, base  # none of the 100 rogue ones
            assert wait_for(lambda: poses[-1].x - p1.x > 0.01, 10), "the controller did not drive"

            # -- a viewer's teleop Twists: refused at the router; the teleop role's drive
            left = TwistMsg(0.0, -1, 0.0, 0.3, 0.0)
            with lock:
                p2 = poses[-1]
            per_odometry(viewer.publisher(viewer.keys.teleop, block=True), left, 20)
            assert status_of(viewer, "base")["safety"]["teleop_accepted"] == 0
            per_odometry(person.publisher(person.keys.teleop, block=True), left, 20)
            assert wait_for(
                lambda: status_of(viewer, "base")["safety"]["teleop_accepted"] >= 20, 10
            )
            assert wait_for(lambda: poses[-1].y - p2.y > 0.01, 10), "the teleop did not drive"

            # -- anyone may engage the e-stop; a viewer cannot release it, not even with a
            # forged message on the engage key; an operator can
            ack, _ = estop(viewer_opt, True, "viewer engages")
            assert ack is not None and ack.estop
            with lock:
                n = len(odom)
            per_odometry(
                viewer.publisher(viewer.keys.estop_release, block=True), EstopMsg(0.0, False), 20
            )
            forged = viewer.publisher(viewer.keys.estop_engage, block=True)
            forged.put(EstopMsg(0.0, False))
            assert wait_for(
                lambda: status_of(viewer, "base")["counters"].get("estop_rejected", 0) >= 1, 10
            )
            with lock:
                held = odom[n:]
            assert len(held) >= 20 and all(m.estop for m in held)
            assert "estop_released" not in status_of(viewer, "base")["counters"]
            ack, _ = estop(op, False)
            assert ack is not None and not ack.estop, "the operator could not release"

            # -- a viewer's Teach never reaches the tracker; an operator's does
            per_odometry(viewer.publisher(viewer.keys.teach, block=True), TeachMsg(0.0), 10)
            images0 = status_of(viewer, "tracker")["counters"]["received_Image"]
            assert wait_for(
                lambda: status_of(viewer, "tracker")["counters"]["received_Image"] > images0 + 3,
                30,
            )
            tr = status_of(viewer, "tracker")
            assert not desired and not tr["has_desired"], tr
            assert "received_Teach" not in tr["counters"], tr["counters"]
            img, _ = teach(op, timeout=20)
            assert img is not None and status_of(viewer, "tracker")["has_desired"]

            # -- a viewer cannot serve or publish a calibration
            good = viewer.query_message(viewer.keys.calibration, CalibrationMsg, 10)
            assert good is not None
            fake = msgspec.structs.replace(good, fx=2 * good.fx, cx=1.0, width=64, height=64)
            viewer.queryable(viewer.keys.calibration, lambda: fake.encode())
            viewer.publisher(viewer.keys.calibration, block=True).put(fake)
            # asked by another session (the viewer's own queries may be answered by its own
            # queryable inside its session, which no router sees)
            replies = [CalibrationMsg.decode(p) for _, p in ctl.query(ctl.keys.calibration, 3)]
            assert replies and all(r.fx == good.fx for r in replies), replies
            cal0 = status_of(viewer, "tracker")["counters"]["received_Calibration"]
            assert wait_for(
                lambda: (
                    status_of(viewer, "tracker")["counters"]["received_Calibration"] >= cal0 + 2
                ),
                15,
            )
            tr = status_of(viewer, "tracker")
            assert not tr["calibration_changed"], tr

        # -- no node process listens on any socket; the router does, on loopback only
        for name in ("base", "camera", "tracker"):
            assert ps.procs[name].poll() is None, ps.log(name)
            assert listening(ps.procs[name].pid) == [], name
        assert listening(router.pid) == [f"127.0.0.1:{port}"]


@pytest.mark.multiprocess
def test_replay_into_a_deployment_publishes_no_command_by_default(tmp_path):
    """Over the deployment's own router, replaying with the operator's certificate (which may
    engage and release the e-stop and teach): by default no command message goes out. With
    ``--allow-commands --force`` the same file's e-stop and teach messages arrive, so the
    count could fail; its Twists still do not, the router's access control drops them."""
    from conftest import count_commands, write_command_recording
    from episervo.launch.isolation import tcp_host_port, wait_listening
    from episervo.runtime import ZenohOptions
    from episervo_services.replay import replay

    dep = make_deployment(tmp_path)
    path = tmp_path / "cmds.mcap"
    write_command_recording(path, dep.robot)
    op = ZenohOptions(connect=(), config=str(dep.client("operator")), robot=dep.robot)
    host, port = tcp_host_port(dep.endpoints[0])
    with Processes(dep, tmp_path / "run") as ps:
        router = ps.start("router", "episervo_services.router")
        assert wait_listening(host, port, 30, lambda: router.poll() is None), ps.log("router")
        with as_role(dep, dep.client("viewer"), "viewer") as sub:
            got = count_commands(sub, dep.robot, odometry=False)
            res = replay(str(path), op, rate=0)
            assert res["withheld_commands"] == 60 and res["messages"] == 20, res
            # the default replay's session closed before the forced one opened, so anything it
            # sent reached the router first: exactly the forced 20 + 20 means none came
            forced = replay(str(path), op, rate=0, allow_commands=True, force=True)
            assert forced["withheld_commands"] == 0, forced
            assert wait_for(
                lambda: got.get("base/estop/*", 0) >= 20 and got.get("tracker/teach", 0) >= 20,
                15,
            ), got
    assert got.get("base/estop/*") == 20 and got.get("tracker/teach") == 20, got
    assert "base/cmd_vel" not in got, got  # the operator may not drive, whatever it replays


def test_docs_list_every_role_with_its_rights():
    """docs/security.md's table says what ROLES grants, role by role."""
    from episervo.deploy import ROLES

    text = (ROOT / "docs" / "security.md").read_text()
    rows = {}
    for ln in text.splitlines():
        cells = [c.strip() for c in ln.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`") and cells[0].endswith("`"):
            rows[cells[0].strip("`")] = cells

    def keys(cell: str) -> tuple[str, ...]:
        return tuple(k.strip().strip("`") for k in cell.split(",") if k.strip() != "-")

    assert set(rows) == {r.name for r in ROLES}, sorted(rows)
    for r in ROLES:
        assert keys(rows[r.name][1]) == r.put, (r.name, rows[r.name][1])
        assert keys(rows[r.name][2]) == r.serve, (r.name, rows[r.name][2])


@pytest.mark.parametrize("station_acl", [True, False], ids=["station-acl", "station-acl-off"])
@pytest.mark.multiprocess
def test_linked_routers_each_check_their_own_clients(tmp_path, station_acl):
    """The two-host layout on one machine (`deploy init --two-hosts`): the station router
    dials the robot's over mutual TLS. A controller certificate on the station drives the
    base on the robot; a viewer certificate on the station does not: its station router
    drops the Twists (with that router's access control off, they arrive: the check can
    fail). The camera's images on the robot reach a tracker certificate on the station. The
    station router's own certificate, straight on the robot's router, cannot release the
    e-stop (an operator's can)."""
    from episervo.deploy.layout import client_config
    from episervo.launch.isolation import tcp_host_port, wait_listening
    from episervo.messages import EstopMsg, ImageMsg, TwistMsg

    # the robot's "other address" is a second loopback address: the station dials it
    dep = make_deployment(tmp_path, two_hosts=True, hosts=("127.0.0.2",))
    conf_path = dep.root / "station-zenoh" / "router.json5"
    station_conf = json.loads(
        "\n".join(ln for ln in conf_path.read_text().splitlines() if not ln.startswith("//"))
    )
    if not station_acl:
        station_conf["access_control"] = {"enabled": False}
        conf_path = tmp_path / "station-router-open.json5"
        conf_path.write_text(json.dumps(station_conf))
    station_ep = tcp_host_port(station_conf["listen"]["endpoints"][0])
    for f in ("robot.toml", "station.toml", "certs/station.pem", "station-zenoh/controller.json5"):
        assert (dep.root / f).is_file(), f
    confs = {
        "viewer": client_config(dep.root, "viewer", [f"tls/127.0.0.1:{station_ep[1]}"]),
        "station-cert": client_config(dep.root, "station", dep.endpoints[:1]),
    }
    for name, c in confs.items():
        (tmp_path / f"{name}.json5").write_text(json.dumps(c))
    host, port = tcp_host_port(dep.endpoints[0])
    with Processes(dep, tmp_path / "run") as ps:
        robot_router = ps.start("router", "episervo_services.router")
        assert wait_listening(host, port, 30, lambda: robot_router.poll() is None)
        station = subprocess.Popen(
            [sys.executable, "-m", "episervo_services.router", "--config", str(conf_path)],
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            stdout=open(tmp_path / "station-router.log", "wb"),
            stderr=subprocess.STDOUT,
        )
        try:
            assert wait_listening(*station_ep, 30, lambda: station.poll() is None)
            got: dict[int, int] = {}
            images: list = []
            releases: list = []
            lock = threading.Lock()

            def on_twist(m):
                with lock:
                    got[m.seq] = got.get(m.seq, 0) + 1

            with (
                as_role(dep, dep.node_config("base"), "base-role") as base,
                as_role(dep, dep.root / "station-zenoh" / "controller.json5", "ctl") as ctl,
                as_role(dep, tmp_path / "viewer.json5", "station-viewer") as viewer,
                as_role(dep, dep.node_config("camera"), "camera-role") as cam,
                as_role(dep, dep.root / "station-zenoh" / "tracker.json5", "trk") as trk,
                as_role(dep, tmp_path / "station-cert.json5", "station-key") as stn,
                as_role(dep, dep.client("operator"), "operator") as op,
            ):
                base.subscribe(base.keys.cmd_vel, TwistMsg, on_twist)
                base.subscribe(base.keys.estop_release, EstopMsg, lambda m: releases.append(m))
                trk.subscribe(trk.keys.image, ImageMsg, lambda m: images.append(m.seq))
                good = ctl.publisher(ctl.keys.cmd_vel, block=True)
                assert ctl.wait_matched([good], 30), "no route from the station to the base"
                cam_pub = cam.publisher(cam.keys.image, block=True)
                assert cam.wait_matched([cam_pub], 30), "no route from the robot to the station"
                bad = viewer.publisher(viewer.keys.cmd_vel, block=True)
                forged = stn.publisher(stn.keys.estop_release, block=True)
                release = op.publisher(op.keys.estop_release, block=True)
                assert op.wait_matched([release], 30)
                for i in range(20):
                    bad.put(TwistMsg(0.0, 1000 + i, 0.5, 0.0, 0.0))
                    forged.put(EstopMsg(0.0, False, "forged with the station's key"))
                    good.put(TwistMsg(0.0, i, 0.1, 0.0, 0.0))
                    cam_pub.put(ImageMsg.from_array(np.zeros((8, 8), np.uint8), 0.0, i))
                release.put(EstopMsg(0.0, False, "operator"))  # sent last, on the same host
                expect = 20 if station_acl else 40

                def all_in() -> bool:
                    with lock:
                        return len(got) >= expect and len(images) >= 20 and len(releases) >= 1

                assert wait_for(all_in, 30), (got, len(images), releases)
                with lock:
                    rogue = sorted(k for k in got if k >= 1000)
                    assert sorted(k for k in got if k < 1000) == list(range(20)), got
                if station_acl:
                    assert rogue == [], rogue
                else:
                    assert rogue == list(range(1000, 1020)), rogue
                # the operator's release (sent after the 20 forged ones) is the only one
                assert [m.reason for m in releases] == ["operator"], releases
        finally:
            station.terminate()
            station.wait(15)
