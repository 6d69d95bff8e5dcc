"""``episervo`` console script: one entry point, one subcommand per job. Each command
module registers its own subcommands; argument parsing lives in the command modules only and
every subcommand calls a typed function."""

from __future__ import annotations

import argparse
import sys

from . import (
    bag_cmds,
    calib_cmds,
    completion_cmds,
    deploy_cmds,
    live_cmds,
    param_cmds,
    protocol_cmds,
    recording_cmds,
    robot_cmds,
    route_cmds,
    run_cmds,
    sim_cmds,
)
from ..argtypes import join_pose_values
from ..program.exits import guarded
from ..program.parser import Parser

COMMAND_MODULES = (
    sim_cmds,
    route_cmds,
    run_cmds,
    robot_cmds,
    live_cmds,
    param_cmds,
    recording_cmds,
    bag_cmds,
    protocol_cmds,
    deploy_cmds,
    calib_cmds,
    completion_cmds,
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="episervo",
        description="Epipolar visual servoing with "
        "panoramic cameras: simulation, services and tools.",
    )
    from .. import __version__

    p.add_argument("--version", action="version", version=f"episervo {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in COMMAND_MODULES:
        mod.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit status. Every error ends in one line on stderr
    (:mod:`.exits`: the statuses, and EPISERVO_DEBUG=1 for tracebacks)."""
    return guarded("episervo", lambda: _dispatch(argv))


def _dispatch(argv: list[str] | None) -> int:
    argv = join_pose_values(list(sys.argv[1:] if argv is None else argv))
    if argv[:1] == ["record"]:  # the recorder service owns its arguments
        from episervo_services import recorder

        p = recorder.parser()
        p.prog = "episervo record"
        return recorder.entry_with(p, argv[1:])
    if argv[:1] == ["view"]:  # so does the viewer
        from episervo_services import viewer

        p = viewer.parser()
        p.prog = "episervo view"
        return viewer.run_node(viewer.make, p, argv[1:])
    args = build_parser().parse_args(argv)
    return guarded(f"episervo {args.command}", lambda: args.func(args))


def entry() -> None:
    sys.exit(main())


if __name__ == "__main__":
    entry()
