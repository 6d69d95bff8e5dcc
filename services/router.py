"""A Zenoh router in a Python node (enough on loopback; a robot install may run zenohd with
deploy/zenoh-router.json5 instead)."""

from __future__ import annotations

import dataclasses
import logging

from episervo.runtime import DEFAULT_ROUTER, Node, node_parser, run_node

log = logging.getLogger("episervo")


class RouterNode(Node):
    def __init__(self, opt, stop=None):
        opt = dataclasses.replace(
            opt, connect=(), listen=opt.listen or (DEFAULT_ROUTER,), mode="router"
        )
        super().__init__("router", opt, stop, liveliness=False)

    def setup(self) -> None:
        log.info("router: listening on %s", ", ".join(self.opt.listen))


def entry(argv=None) -> int:
    p = node_parser("episervo-router", "Zenoh router for episervo.")
    return run_node(lambda a, opt, stop: RouterNode(opt, stop), p, argv)


if __name__ == "__main__":
    raise SystemExit(entry())
