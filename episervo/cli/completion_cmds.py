"""``episervo completion bash|zsh|...``: the shell completion script of the whole command
(every subcommand, flag and choice, with file and folder names where an argument is a
path), made from the parser itself by shtab. README, "Shell completion", says how to enable
it."""

from __future__ import annotations

import argparse
import re

#: metavars of folders and of files; argument names (dest) of folders and of files
_DIR_METAVAR = re.compile(r"DIR")
_FILE_METAVAR = re.compile(r"FILE|IMAGE|\.[A-Za-z0-9]+$")
_DIR_DESTS = ("dir", "out", "run", "run_dir")
_FILE_DESTS = ("file", "output", "image", "save", "config", "doc", "record", "ground_truth")


def path_kind(a: argparse.Action) -> str | None:
    """ "dir" or "file" when the argument is a path (by its metavar, else its name), else
    None: for shtab's completion, and for the test that feeds bad paths to every command."""
    if a.choices is not None or a.nargs == 0 or isinstance(a, argparse._SubParsersAction):
        return None
    if a.metavar is not None:
        m = str(a.metavar)
        return "dir" if _DIR_METAVAR.search(m) else "file" if _FILE_METAVAR.search(m) else None
    return "dir" if a.dest in _DIR_DESTS else "file" if a.dest in _FILE_DESTS else None


def leaf_parsers(p: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(subcommand words, parser) of every command that has no subcommands of its own."""
    subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, p
        return
    for name, sp in subs[0].choices.items():
        yield from leaf_parsers(sp, (*path, name))


def _shells() -> tuple[str, ...]:
    try:
        import shtab
    except ImportError:  # checked again, with the fix, when the command runs
        return ("bash", "zsh", "tcsh")
    return tuple(shtab.SUPPORTED_SHELLS)


def full_parser() -> argparse.ArgumentParser:
    """The ``episervo`` parser with the real options of ``record`` and ``view`` (they
    parse their own arguments, so the main parser only names them)."""
    from episervo_services import recorder, viewer

    from .main import build_parser

    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    for name, own in (("record", recorder.parser()), ("view", viewer.parser())):
        own.prog = f"episervo {name}"
        sub.choices[name] = own
    return p


def mark_paths(p: argparse.ArgumentParser) -> None:
    """Tell shtab which arguments are folders or files (:func:`path_kind`), in every
    subparser."""
    import shtab

    for _, leaf in leaf_parsers(p):
        for a in leaf._actions:
            kind = path_kind(a)
            if kind is not None:
                a.complete = shtab.DIRECTORY if kind == "dir" else shtab.FILE


def cmd_completion(args) -> int:
    try:
        import shtab
    except ImportError:
        from ..errors import ConfigError

        raise ConfigError(
            "shell completion needs shtab: pip install shtab (it is in pyproject's "
            "dependencies: reinstall with `make venv`)"
        ) from None
    p = full_parser()
    mark_paths(p)
    print(shtab.complete(p, shell=args.shell))
    return 0


def register(sub) -> None:
    c = sub.add_parser(
        "completion",
        help="print the shell completion script (README: Shell completion)",
        description="Prints the completion script of episervo for SHELL. bash: "
        "`episervo completion bash > ~/.local/share/bash-completion/completions/episervo`; "
        "zsh: `episervo completion zsh > ~/.zfunc/_episervo` with ~/.zfunc on fpath.",
    )
    c.add_argument("shell", choices=_shells(), metavar="SHELL", help=", ".join(_shells()))
    c.set_defaults(func=cmd_completion)
