"""The argument parser of every entry point (the ``episervo`` command, its subcommands and
the node programs): a usage error is one line, ``PROG: error: WHAT (try 'PROG --help')``,
with close matches for a misspelt subcommand, choice or flag, and exit status 2."""

from __future__ import annotations

import argparse
import sys
import threading
from typing import NoReturn

from ..suggest import close_matches, did_you_mean
from .exits import EXIT_USAGE

#: the parser (of a subcommand, possibly) that was left with unrecognized arguments
_owner = threading.local()


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors and suggestions (the module docstring). Subparsers made
    with ``add_subparsers`` are of this class too."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (try '{self.command()} --help')\n")

    def command(self) -> str:
        """How the user runs this program: ``prog``, or ``python -m episervo_services.X`` for a node
        program (prog ``episervo-X``) started as a module."""
        spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        name = getattr(spec, "name", "") or ""
        if self.prog.startswith("episervo-") and name.startswith(
            ("episervo_services.", "episervo_sim.")
        ):
            return f"python -m {name}"
        return self.prog

    def _check_value(self, action: argparse.Action, value) -> None:
        if action.choices is not None and value not in action.choices:
            names = [str(c) for c in action.choices]
            tail = did_you_mean(str(value), names) or (
                f" (choose from {', '.join(map(repr, names))})"
            )
            raise argparse.ArgumentError(action, f"invalid choice: {value!r}{tail}")

    def parse_known_args(self, args=None, namespace=None):
        ns, extras = super().parse_known_args(args, namespace)
        if extras and getattr(_owner, "parser", None) is None:
            _owner.parser = self  # the deepest subparser returns first
        return ns, extras

    def parse_args(self, args=None, namespace=None):
        _owner.parser = None
        ns, extras = self.parse_known_args(args, namespace)
        owner = getattr(_owner, "parser", None) or self
        _owner.parser = None
        if extras:
            owner.error(owner.unrecognized(extras))
        return ns

    def unrecognized(self, extras: list[str]) -> str:
        """The error for arguments nobody took, a close flag suggested for each misspelt one."""
        # compared without the dashes, which every flag shares
        flags = {f.lstrip("-"): f for f in self._option_string_actions if len(f.lstrip("-")) > 1}
        parts = []
        for a in extras:
            found = close_matches(a.split("=", 1)[0].lstrip("-"), flags) if a[:1] == "-" else []
            alts = " or ".join(repr(flags[f]) for f in found)
            parts.append(f"{a} (did you mean {alts}?)" if found else a)
        return "unrecognized arguments: " + ", ".join(parts)
