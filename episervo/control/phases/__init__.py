"""The phases of the controller, one module each (ALIGN, ROTATE, DISAMBIGUATE, TRANSLATE).

A module that defines a :class:`PhaseHandler` subclass with a ``phase`` is found here by
itself; its ``transitions`` join the machine's table (:mod:`episervo.control.transitions`).
"""

from __future__ import annotations

import importlib
import pkgutil

from ..types import Phase
from .base import Context, Outcome, PhaseHandler, RunMemory, Transition


def handler_classes() -> dict[Phase, type[PhaseHandler]]:
    """Every phase handler class, by the phase it runs."""
    for info in pkgutil.iter_modules(__path__):
        if info.name != "base":
            importlib.import_module(f"{__name__}.{info.name}")
    out: dict[Phase, type[PhaseHandler]] = {}
    for cls in PhaseHandler.__subclasses__():
        if getattr(cls, "phase", None) is not None:
            out[cls.phase] = cls
    return out


__all__ = ["Context", "Outcome", "PhaseHandler", "RunMemory", "Transition", "handler_classes"]
