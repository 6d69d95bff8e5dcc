"""A Zenoh router in a Python node. Without flags it listens on tcp/127.0.0.1:7447; with
``--config`` (a deployment's DIR/zenoh/router.json5: TLS, mutual authentication, access
control) it listens where the file says unless ``--listen`` is given. zenohd reads the same
files. ``--link ENDPOINT`` connects it to another router (a robot host's router and a
station's: deploy/two-hosts/)."""

from __future__ import annotations

import dataclasses
import logging

from episervo.runtime import DEFAULT_ROUTER, Node, node_parser, run_node

log = logging.getLogger("episervo")


class RouterNode(Node):
    """links: endpoints of other routers this one connects to (it retries while they are
    unreachable, and again when a link drops)."""

    def __init__(self, opt, stop=None, links: tuple[str, ...] = ()):
        default = () if opt.config else (DEFAULT_ROUTER,)
        opt = dataclasses.replace(
            opt, connect=tuple(links), listen=opt.listen or default, mode="router"
        )
        super().__init__("router", opt, stop, liveliness=False)

    def setup(self) -> None:
        where = self.opt.listen or ("the endpoints of " + str(self.opt.config),)
        log.info("router: listening on %s", ", ".join(where))
        if self.opt.connect:
            log.info("router: linked to %s", ", ".join(self.opt.connect))


def entry(argv=None) -> int:
    p = node_parser("episervo-router", "Zenoh router for episervo.")
    p.add_argument(
        "--link",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="another router to connect to (repeatable), e.g. the robot host's",
    )
    p.set_defaults(discover=False)  # a router listens; it never joins a launch by itself
    return run_node(lambda a, opt, stop: RouterNode(opt, stop, tuple(a.link)), p, argv)


if __name__ == "__main__":
    raise SystemExit(entry())
