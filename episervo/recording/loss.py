"""What a recorder missed: every message on a numbered key (a camera's images, the base's
odometry and pose) that was published and is not in the recording, counted by why.

- ``seq_gaps``: a ``seq`` missing between two received (lost on the way, or dropped under
  congestion);
- ``before_first_or_after_last``: published, by the publisher's own count, but neither
  received nor in a gap: before the first one received (while the publisher's session
  learnt the recorder's subscription) or after the last (while it stopped); known once the
  publisher's count is (at the recorder's end);
- ``queue_full``: received while the writer's queue held its limit;
- ``write_error``: the writer could not write it;
- ``after_close``: received after the writer had finished (a handler that outlived the
  recorder's stop).

Images left out on purpose (``--image-rate``) are counted apart, as ``left_out``. So, for a
publisher that numbers every message it publishes: published = recorded + missed +
left_out, exactly. A publisher's processes (lives) are told apart by pid: published is the
sum, over every life, of what it published while recorded, and is stated only when every
life's count is known; else it is None and ``unknown_why`` says why (a life killed before
it wrote its counters), never a wrong exact number.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from .gaps import SeqGaps, numbered_tail

#: who publishes a numbered key: its node's name and the counter of the messages it put
PUBLISHERS = {
    "camera/image": ("camera", "published_Image"),
    "base/odom": ("base", "published_Odometry"),
    "sim/pose": ("base", "published_Pose"),
}
#: the MCAP metadata record in which a recorder states what it missed, at its close
MISSED_METADATA = "episervo.missed"
#: why a received message was not written
DROPS = ("queue_full", "write_error", "after_close")


@dataclass
class Life:
    """One process of a publisher: ``start``, its count when the recorder began (0 for one
    begun since: all it published came while recorded); ``end``, its count at its end, or at
    the recorder's (None: not known yet, or never: killed before it wrote its counters)."""

    start: int = 0
    end: int | None = None


class Missed:
    """What a recorder missed on its numbered keys, by why (see the module docstring).

    The recorder calls :meth:`received` for every message it receives, :meth:`dropped` for
    one it could not write, :meth:`left_out` for one its image policy left out, and tells
    each key's publisher's lives, by pid: :meth:`began` (running when it began, with its
    count then, or begun since), :meth:`ended` (a life's count at its end, or at the
    recorder's), :meth:`not_known` (a life whose pid or count cannot be learnt), and
    :meth:`end_counted` once the counts at its end are taken. Not thread-safe: the recorder
    holds its lock."""

    def __init__(self):
        self.seq = SeqGaps()
        self.drops: dict[str, dict[str, int]] = {}
        self.skipped: dict[str, int] = {}
        self.lives: dict[str, dict[int, Life]] = {}  # by key, by pid, in the order seen
        self.unknown: dict[str, str] = {}  # by key: why its published count cannot be known
        self.at_end = False

    def received(self, key: str, payload: bytes) -> None:
        self.seq.add(key, payload)

    def dropped(self, key: str, why: str) -> None:
        if why not in DROPS:
            raise ValueError(f"a drop is one of {DROPS}, got {why!r}")
        d = self.drops.setdefault(key, {})
        d[why] = d.get(why, 0) + 1

    def left_out(self, key: str) -> None:
        self.skipped[key] = self.skipped.get(key, 0) + 1

    def began(self, key: str, pid: int, count_before: int | None = None) -> None:
        """Life ``pid`` of ``key``'s publisher: running when the recorder began, having put
        ``count_before`` then (what it put before is no loss), or begun since (None)."""
        lives = self.lives.setdefault(key, {})
        if count_before is not None:
            lives.setdefault(pid, Life()).start = count_before
        else:
            lives.setdefault(pid, Life())

    def ended(self, key: str, pid: int, count: int) -> None:
        """Life ``pid``'s count at its end (its counters file), or at the recorder's end
        (its status, taken once nothing more is received)."""
        self.lives.setdefault(key, {}).setdefault(pid, Life()).end = count

    def not_known(self, key: str, why: str) -> None:
        """``key``'s published count cannot be known (the first reason is kept)."""
        self.unknown.setdefault(key, why)

    def end_counted(self) -> None:
        """The counts at the recorder's end are taken: a life still without one has none."""
        self.at_end = True

    def keys(self) -> list[str]:
        """The numbered keys heard of: received, dropped or published."""
        published = {k for k, ls in self.lives.items() if any(x.end for x in ls.values())}
        seen = set(self.seq.received) | set(self.drops) | published
        return sorted(k for k in seen if numbered_tail(k) is not None)

    def published(self, key: str) -> tuple[int | None, str | None]:
        """What ``key``'s publisher put while recorded, summed over its lives, and None with
        why when it cannot be known."""
        if key in self.unknown:
            return None, self.unknown[key]
        lives = self.lives.get(key)
        if not lives:
            return None, "no count from its publisher (not an episervo node, or --keys)"
        pids = list(lives)
        unended = [p for p in pids if lives[p].end is None]
        many = f"its publisher restarted (pids {', '.join(map(str, pids))}): " if pids[1:] else ""
        if unended[:1] == pids[-1:] and not self.at_end:
            return None, many + "its count is taken at the recorder's end"
        if unended:
            return None, many + (
                f"pid {unended[0]} left no count (killed before it wrote its counters?)"
            )
        return sum(x.end - x.start for x in lives.values() if x.end is not None), None

    def summary(self) -> dict[str, dict]:
        """By numbered key: ``missed`` (every published message not recorded, left-out ones
        apart: published - received + dropped when published is known, else the seq gaps
        and drops, a lower bound), ``why`` (the causes above, each a count;
        ``before_first_or_after_last`` None while not known), ``published`` (None: not
        known) and ``unknown_why`` (why not, or why the causes do not add up), ``received``,
        ``left_out``, ``restarts`` (seq going far back), ``lives`` (the publisher's pids)."""
        out = {}
        for key in self.keys():
            received = self.seq.received.get(key, 0)
            gaps = self.seq.gaps(key)
            drops = self.drops.get(key, {})
            dropped = sum(drops.values())
            published, unknown = self.published(key)
            edges = None
            if published is not None and received - dropped > published:
                unknown = (
                    f"{received - dropped} received and not dropped, more than the "
                    f"{published} its publisher counted: the counts do not match"
                )
                published = None
            elif published is not None:
                edges = published - received - gaps
                if edges < 0:  # numbers in the gaps it never put (a frame it could not grab)
                    unknown = (
                        f"{-edges} more received or in seq gaps than published: the gaps "
                        "hold numbers never published, so losses outside them are not known"
                    )
                    edges = None
            why = {
                "seq_gaps": gaps,
                "before_first_or_after_last": edges,
                **{d: drops.get(d, 0) for d in DROPS},
            }
            out[key] = {
                "missed": gaps + dropped if published is None else published - received + dropped,
                "why": why,
                "published": published,
                "unknown_why": unknown,
                "received": received,
                "left_out": self.skipped.get(key, 0),
                "restarts": self.seq.restarts.get(key, 0),
                "lives": list(self.lives.get(key, {})),
            }
        return out

    def metadata(self) -> dict[str, str]:
        """The summary as an MCAP metadata record's string map (key -> JSON)."""
        return {k: json.dumps(v, sort_keys=True) for k, v in self.summary().items()}


def from_metadata(meta: dict[str, str]) -> dict[str, dict]:
    """:meth:`Missed.summary` back from its metadata record (entries that do not parse are
    left out)."""
    out = {}
    for k, v in meta.items():
        try:
            d = json.loads(v)
        except ValueError:
            continue
        if isinstance(d, dict) and isinstance(d.get("missed"), int):
            out[k] = d
    return out


def missed_line(summary: dict[str, dict] | None) -> str:
    """One line for ``info``: how many messages were missed on which key, and why."""
    if summary is None:
        return (
            "not stated (the recorder did not close this file, an older recorder, or a "
            "split part before the last)"
        )
    if not summary:
        return "nothing on a numbered key"
    parts = []
    for key in sorted(summary):
        s = summary[key]
        tail = numbered_tail(key) or key
        pub = "" if s["published"] is None else f" of {s['published']} published"
        extra = f", {s['left_out']} left out by --image-rate" if s["left_out"] else ""
        if s.get("unknown_why"):  # an older recorder's summary has none
            what = "published not known" if s["published"] is None else "causes not known"
            extra += f" ({what}: {s['unknown_why']})"
        least = "at least " if s["published"] is None and s.get("unknown_why") else ""
        if s["missed"]:
            why = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in s["why"].items() if v)
            parts.append(f"{tail} {least}{s['missed']}{pub} ({why}){extra}")
        else:
            parts.append(f"{tail} {least}0{pub}{extra}")
    return "; ".join(parts)
