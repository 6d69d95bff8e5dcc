"""A base's restart state: the e-stop latch (written and synced at every change, so a base
restarted after a crash comes up latched if it was) and its last pose, step and time (so a
simulated base resumes where it was)."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..errors import ConfigError


@dataclass
class BaseState:
    """estop, estop_reason: the latch. pose: (x m, y m, theta rad) last published; seq, t:
    the step and time of that publication."""

    estop: bool = False
    estop_reason: str = ""
    pose: list[float] | None = None
    seq: int = 0
    t: float = 0.0
    extra: dict = field(default_factory=dict)


def load_state(path: str | Path) -> BaseState | None:
    """The saved state, or None if there is none. A file that cannot be read as a state is
    a ConfigError naming it (a corrupt latch must not silently read as released)."""
    p = Path(path)
    if not p.exists():
        return None
    try:
        d = json.loads(p.read_text())
        return BaseState(**d)
    except (OSError, ValueError, TypeError) as exc:
        raise ConfigError(
            f"unreadable base state ({exc}); remove it only if the robot is known to be safe",
            str(p),
        ) from None


def save_state(path: str | Path, state: BaseState, sync: bool) -> None:
    """Write atomically (a crash leaves the old or the new state, never half of one); with
    ``sync``, to the disk before returning (the e-stop latch)."""
    p = Path(path)
    tmp = p.with_name(p.name + f".tmp{os.getpid()}")
    with open(tmp, "w") as f:
        f.write(json.dumps(asdict(state)))
        if sync:
            f.flush()
            os.fsync(f.fileno())
    os.replace(tmp, p)
    if sync:
        fd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
