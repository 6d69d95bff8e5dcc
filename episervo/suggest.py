"""Close matches for a misspelt name ("did you mean ...?"): subcommands, flags, launch-file
keys, live keys. One rule everywhere: :func:`difflib.get_close_matches` (ratio >= 0.6), the
closest first."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

#: difflib's similarity ratio a candidate needs to be suggested
CUTOFF = 0.6


def close_matches(word: str, choices: Iterable[str], n: int = 3) -> list[str]:
    """Up to ``n`` of ``choices`` close to ``word``, the closest first, and only those about
    as close as the closest (within 0.1 of its ratio); none: []."""
    found = difflib.get_close_matches(word, list(dict.fromkeys(choices)), n=n, cutoff=CUTOFF)
    ratio = [difflib.SequenceMatcher(None, word, f).ratio() for f in found]
    return [f for f, r in zip(found, ratio) if r >= ratio[0] - 0.1]


def did_you_mean(word: str, choices: Iterable[str], n: int = 3) -> str:
    """``"; did you mean 'x'?"`` (or ``'x' or 'y'``) for a misspelt ``word``, "" when nothing
    is close: the tail of a one-line error."""
    found = close_matches(word, choices, n)
    if not found:
        return ""
    quoted = [repr(f) for f in found]
    alts = quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]
    return f"; did you mean {alts}?"
