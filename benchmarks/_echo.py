"""Bare Zenoh hop for the latency baseline: re-publish each message's first 8 bytes (the
sequence number) plus ``pad`` bytes on another key, at once, from a callback."""

import sys
import threading

import zenoh

from episervo.transport import ZenohOptions, install_signal_handlers, zenoh_config

connect, key_in, key_out, pad = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
stop = threading.Event()
install_signal_handlers(stop)
with zenoh.open(zenoh_config(ZenohOptions(connect=(connect,)))) as s:
    pub = s.declare_publisher(key_out)
    filler = b"\0" * pad
    sub = s.declare_subscriber(key_in, lambda smp: pub.put(smp.payload.to_bytes()[:8] + filler))
    token = s.liveliness().declare_token(f"bench/alive/{key_out.replace('/', '_')}")
    stop.wait()
    sub.undeclare()
    token.undeclare()
