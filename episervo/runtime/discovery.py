"""Find the running robot: the live launch a tool or a hand-started node joins when it is
given no endpoint (``--connect``) and no Zenoh config (``--config``).

The launch is the newest live one of this checkout (:mod:`.runs`), or the one named by
``--run DIR`` or ``--robot NAME``. A secure launch (every launch unless ``--insecure``) is
joined with the client config of its deployment: ``clients/<role>.json5`` for people and
tools (``--as operator|teleop|viewer``), ``zenoh/<name>.json5`` for a node of the launch."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError
from .runs import live_records, records

#: the identities a person or a tool may take in a secure launch (``--as``)
PEOPLE = ("operator", "teleop", "viewer")


class NoLaunchFound(ConfigError):
    """No live launch matches: says how to start or name one."""


@dataclass(frozen=True)
class Found:
    """Where to join: the endpoint, the robot, and the Zenoh client config (None for a
    plain launch). run: the launch's run folder."""

    connect: str
    robot: str
    config: str | None
    run: str


def _describe(recs: list[dict]) -> str:
    return ", ".join(f"{r['robot']} ({r['id']})" for r in recs[:5])


def find_launch(
    run: str | None = None, robot: str | None = None, prefer: str | None = None
) -> dict:
    """The record of the live launch named by ``run`` (its folder) or ``robot``, else the
    newest live one: a robot's launch before a router alone (``episervo router``), so that
    e-stop, teach, param and stop reach the robot. ``prefer="router"`` (replay) takes only a
    router alone unless one is named: a replay into a live robot would feed its controller.
    NoLaunchFound says what is running instead and how to start one."""
    live = live_records()
    live.sort(key=lambda r: r.get("kind", "launch") == "launch", reverse=True)  # stable
    if prefer == "router" and run is None and robot is None:
        routers = [r for r in live if r.get("kind") == "router"]
        if not routers:
            raise NoLaunchFound(
                "no `episervo router` is running for the replay (start one with `episervo "
                "router --detach`, or use `replay --with-router`; a replay into a live robot "
                "needs --run RUN or --connect ENDPOINT)"
            )
        return routers[0]
    if run is not None:
        want = Path(run).resolve()
        hit = [r for r in live if Path(r["run"]) == want]
        if not hit:
            ended = [r for r in records() if Path(r["run"]) == want]
            why = f"the launch of {run} has {ended[0]['state']}" if ended else f"no launch of {run}"
            raise NoLaunchFound(f"{why}; `episervo ps` lists the runs of this checkout")
        return hit[0]
    if robot is not None:
        hit = [r for r in live if r["robot"] == robot]
        if not hit:
            others = f" (live: {_describe(live)})" if live else ""
            raise NoLaunchFound(
                f"no live launch of robot {robot!r}{others}; `episervo ps` lists the runs, or "
                "give --connect ENDPOINT for a robot this checkout did not launch"
            )
        return hit[0]
    if not live:
        raise NoLaunchFound(
            "no running launch found (start one with `episervo launch deploy/sim.toml "
            "--detach`; `episervo ps` lists the runs; or give --connect ENDPOINT / --config "
            "FILE for a robot this checkout did not launch)"
        )
    return live[0]


def client_config(rec: dict, role: str) -> str | None:
    """The Zenoh config that joins the launch of ``rec`` as ``role`` (a person's
    ``operator``/``viewer``, or a node's name), or None for a plain launch. ConfigError when
    the secure launch has no identity of that name."""
    clients = rec.get("clients")
    if not clients:
        return None
    root = Path(clients).parent
    for f in (Path(clients) / f"{role}.json5", root / "zenoh" / f"{role}.json5"):
        if f.is_file():
            return str(f)
    have = sorted(p.stem for p in Path(clients).glob("*.json5"))
    raise ConfigError(
        f"the secure launch {rec['id']} has no identity {role!r} (--as takes one of "
        f"{', '.join(have) or 'none'})"
    )


def discover(run: str | None, robot: str | None, role: str, prefer: str | None = None) -> Found:
    rec = find_launch(run, robot, prefer)
    return Found(
        connect=rec["connect"],
        robot=rec["robot"],
        config=client_config(rec, role),
        run=rec["run"],
    )
