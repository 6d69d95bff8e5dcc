"""Which clock a recorded key's stamps are on: simulated (lockstep time from 0), a host's wall
clock (epoch), or none; the recorder states each key's in a metadata record at its close."""

from __future__ import annotations

#: a stamp below this (about three years after the epoch) is simulated time, which starts at 0
SIMULATED_BELOW_S = 1e8
#: the MCAP metadata record in which a recorder states each key's clock
CLOCKS_METADATA = "episervo.clocks"


def clock_of(stamp_s: float | None) -> str:
    """ "simulated" (lockstep time from 0), "epoch" (a host's wall clock) or "none"."""
    if stamp_s is None:
        return "none"
    return "simulated" if stamp_s < SIMULATED_BELOW_S else "epoch"


def clocks_summary(clocks: dict[str, str]) -> str:
    """One line: "epoch" or "simulated" when every stamped key agrees, else what each uses."""
    kinds = {c for c in clocks.values() if c != "none"}
    if len(kinds) <= 1:
        return kinds.pop() if kinds else "none"
    by = {k: sorted(key.split("/", 2)[-1] for key, c in clocks.items() if c == k) for k in kinds}
    return "mixed: " + "; ".join(f"{k} on {', '.join(v)}" for k, v in sorted(by.items()))
