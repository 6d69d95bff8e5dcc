"""argparse argument types shared by the command line, the node entry points and a user's
driver program (poses, numbers, fractions, frames, pairs). Any layer above the core may
import it: it imports only :mod:`episervo.errors` and :mod:`episervo.frames`."""

from __future__ import annotations

import argparse
import math

from .errors import InputError
from .frames import parse_pose

#: options whose value is a pose (may start with a minus sign: ``--start -3,2,45deg``)
POSE_OPTIONS = ("--start", "--goal", "--pose")


def pose_arg(text: str) -> tuple[float, float, float]:
    """argparse type: x,y,theta in metres and radians, or with a 'deg' suffix in degrees."""
    try:
        return parse_pose(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def join_pose_values(argv: list[str], options=POSE_OPTIONS) -> list[str]:
    """``--start -3,2,0`` -> ``--start=-3,2,0``: argparse takes a value that starts with '-'
    (and is not a plain negative number) for an option, and would refuse it."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if (
            a in options
            and i + 1 < len(argv)
            and argv[i + 1].startswith("-")
            and "," in argv[i + 1]
        ):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def floats_arg(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")


def nonneg_arg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return v


def positive_arg(text: str) -> float:
    v = nonneg_arg(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def fraction_arg(text: str) -> float:
    v = nonneg_arg(text)
    if v >= 1:
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 1), got {text!r}")
    return v


def frames_arg(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a whole number of frames, got {text!r}"
        ) from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a number of frames >= 0, got {text!r}")
    return v


def int_at_least(least: int, what: str = "a whole number"):
    """An argparse type: an integer >= ``least`` (``what`` names it in the error)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if v < least:
            raise argparse.ArgumentTypeError(f"expected {what} >= {least}, got {text!r}")
        return v

    return parse


def tolerance_arg(text: str) -> tuple[float, float]:
    v = floats_arg(text)
    if len(v) != 2 or not all(math.isfinite(x) and x > 0 for x in v):
        raise argparse.ArgumentTypeError(f"expected M,DEG (two numbers > 0), got {text!r}")
    return (v[0], v[1])


def pair_arg(kind: type, what: str):
    """argparse type: two numbers "A,B" of ``kind`` (int or float); ``what`` names them in
    the error (e.g. "X,Y pixels")."""

    def parse(text: str):
        try:
            a, b = (kind(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        return a, b

    return parse
