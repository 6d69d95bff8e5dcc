"""``--cluster ADDRESS`` (sim/executors.py): the runs of ``sweep`` and ``route sweep`` on a
Dask cluster give the same table and JSON (less wall times) as the same seeds run here; an
address that does not answer, a missing dask and --workers with --cluster are one line each.

The cluster is a loopback LocalCluster of two worker processes in this venv (no dashboard,
no other port): the multi-process tier."""

from __future__ import annotations

import json
import sys

import pytest

from episervo.cli.main import main


def _no_wall(obj):
    """``obj`` without its wall-clock figures (the only thing that differs between hosts)."""
    if isinstance(obj, dict):
        return {k: _no_wall(v) for k, v in obj.items() if "wall" not in k}
    if isinstance(obj, list):
        return [_no_wall(v) for v in obj]
    return obj


@pytest.fixture(scope="module")
def cluster():
    """The scheduler address of a LocalCluster: 2 worker processes, 1 thread each, loopback
    (every port it opens on 127.0.0.1)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        processes=True,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=None,
        # its HTTP server (health, metrics) even without a dashboard: a free loopback port,
        # not 8787, which a concurrent cluster may hold
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
    ) as lc:
        yield lc.scheduler_address


@pytest.fixture(scope="module")
def tiny_route(tmp_path_factory):
    """A 4.7 m route with one turn, taught in the warehouse with ideal features."""
    from episervo_sim.route_run import teach_route
    from episervo_sim.scenario import load_scenario

    sc = load_scenario("warehouse").with_run(features="ideal")
    out = tmp_path_factory.mktemp("route") / "tiny"
    teach_route(sc, [(-7, 5), (-4, 5), (-4, 3)], out, features="ideal")
    return out


def _run(argv, capsys) -> tuple[int, str]:
    rc = main(argv)
    return rc, capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.multiprocess
def test_route_sweep_on_a_cluster_gives_the_local_table(cluster, tiny_route, tmp_path, capsys):
    common = ["route", "sweep", str(tiny_route), "--repeats", "3", "--quiet"]
    rc_here, table_here = _run(common + ["--workers", "1", "--out", str(tmp_path / "here")], capsys)
    rc_there, table_there = _run(
        common + ["--cluster", cluster, "--out", str(tmp_path / "there")], capsys
    )
    here = json.loads((tmp_path / "here" / "route_sweep.json").read_text())
    there = json.loads((tmp_path / "there" / "route_sweep.json").read_text())
    assert here["summary"]["repeats"] == len(here["runs"]) == 3, here["summary"]
    assert rc_here == rc_there
    assert table_here.replace("here", "there") == table_there
    assert _no_wall(here) == _no_wall(there)
    assert [r["repeat"] for r in there["runs"]] == [0, 1, 2]  # in the jobs' order


@pytest.mark.slow
@pytest.mark.multiprocess
def test_sweep_on_a_cluster_gives_the_local_table(cluster, tmp_path, capsys):
    common = ["sweep", "--scenario", "paper", "--features", "ideal", "--starts", "4", "--quiet"]
    rc_here, table_here = _run(common + ["--workers", "1", "--out", str(tmp_path / "here")], capsys)
    rc_there, table_there = _run(
        common + ["--cluster", cluster, "--out", str(tmp_path / "there")], capsys
    )
    here = json.loads((tmp_path / "here" / "sweep.json").read_text())
    there = json.loads((tmp_path / "there" / "sweep.json").read_text())
    assert len(here["runs"]) == 4 and rc_here == rc_there == 0
    assert table_here.replace("here", "there") == table_there
    assert _no_wall(here) == _no_wall(there)


def test_an_address_that_does_not_answer_is_one_line_naming_it_and_the_fix(
    monkeypatch, tmp_path, capsys
):
    pytest.importorskip("distributed")
    from episervo_sim import executors

    monkeypatch.setattr(executors, "CLUSTER_TIMEOUT_S", 1.0)
    rc = main(["sweep", "--starts", "2", "--quiet", "--cluster", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and "tcp://127.0.0.1:9" in err, err
    assert "within 1 s" in err and "dask scheduler" in err, err
    rc = main(["sweep", "--starts", "2", "--quiet", "--cluster", "nonsense"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "tcp://HOST:PORT" in err, err


def test_without_dask_the_flag_says_what_to_install(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    rc = main(["sweep", "--starts", "2", "--quiet", "--cluster", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert "pip install 'episervo[cluster]'" in err, err


def test_workers_and_cluster_together_are_refused(capsys):
    rc = main(["sweep", "--starts", "2", "--quiet", "--workers", "2", "--cluster", "x:1"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "not both" in err, err
