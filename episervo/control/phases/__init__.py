"""The phases of the controller, one module each (ALIGN, ROTATE, DISAMBIGUATE, TRANSLATE).

:data:`PHASE_HANDLERS` lists every phase's class: adding a phase is adding its module, its
name in :class:`~episervo.control.types.Phase`, its transitions in
:mod:`episervo.control.transitions` and its class here.
"""

from __future__ import annotations

from .align import Align
from .base import Context, Outcome, PhaseHandler, RunMemory, Transition
from .disambiguate import Disambiguate
from .rotate import Rotate
from .translate import Translate

#: every phase handler class, in run order
PHASE_HANDLERS: tuple[type[PhaseHandler], ...] = (Align, Rotate, Disambiguate, Translate)

__all__ = [
    "PHASE_HANDLERS",
    "Context",
    "Outcome",
    "PhaseHandler",
    "RunMemory",
    "Transition",
]
