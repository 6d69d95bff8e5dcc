"""The refusal of a package's old name: ``sim/`` and ``services/`` install as
``episervo_sim`` and ``episervo_services``, and imported by their folder names they say so."""

import sys


def refuse_old_name(old: str, new: str, what: str) -> None:
    """Called by ``old``'s ``__init__`` when imported under that name: ``python -m old.X``
    ends with one line (exit status 1); an import elsewhere raises ImportError."""
    hint = (
        f"{what} installs as {new} now: python -m {new}.X, "
        f'module = "{new}.X" in launch files (not {old}.X)'
    )
    if sys.argv and sys.argv[0] == "-m":
        sys.exit(f"error: {hint}")
    raise ImportError(hint)
