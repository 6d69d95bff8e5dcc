"""Bare Zenoh hop for the latency baseline: re-publish each message's first 8 bytes (the
sequence number) plus ``pad`` bytes on another key, at once, from a callback. At exit it
writes the callback's own time per message (payload read + put; p50, ms) to ``stats_file``,
the bare counterpart of the services' ``io_ms_p50``."""

import json
import sys
import threading
import time

import zenoh

from episervo.runtime import ZenohOptions, install_signal_handlers, zenoh_config

connect, key_in, key_out, pad, stats_file = (
    sys.argv[1],
    sys.argv[2],
    sys.argv[3],
    int(sys.argv[4]),
    sys.argv[5],
)
stop = threading.Event()
install_signal_handlers(stop)
spent: list[float] = []
with zenoh.open(zenoh_config(ZenohOptions(connect=(connect,)))) as s:
    pub = s.declare_publisher(key_out)
    filler = b"\0" * pad

    def forward(smp) -> None:
        t = time.perf_counter()
        pub.put(smp.payload.to_bytes()[:8] + filler)
        spent.append((time.perf_counter() - t) * 1e3)

    sub = s.declare_subscriber(key_in, forward)
    token = s.liveliness().declare_token(f"bench/alive/{key_out.replace('/', '_')}")
    stop.wait()
    sub.undeclare()
    token.undeclare()
spent.sort()
with open(stats_file, "w") as f:
    json.dump({"n": len(spent), "p50_ms": spent[len(spent) // 2] if spent else None}, f)
