"""A Zenoh router in a Python session (enough on loopback; a robot install may run zenohd
with deploy/zenoh-router.json5 instead)."""

from __future__ import annotations

import argparse
import threading

import zenoh

from episervo.transport import ZenohOptions, base_parser, log, run_entry, zenoh_config


def main(cfg: None, opt: ZenohOptions, stop: threading.Event | None = None) -> int:
    stop = stop or threading.Event()
    opt = ZenohOptions(connect=(), listen=opt.listen or ("tcp/127.0.0.1:7447",),
                       config=opt.config, mode="router", robot=opt.robot)
    session = zenoh.open(zenoh_config(opt))
    try:
        log.info("router: listening on %s", ", ".join(opt.listen))
        stop.wait()
    finally:
        session.close()
    return 0


def entry(argv=None) -> int:
    p: argparse.ArgumentParser = base_parser("episervo-router", "Zenoh router for episervo.")
    return run_entry(main, lambda a: None, p, argv)


if __name__ == "__main__":
    raise SystemExit(entry())
