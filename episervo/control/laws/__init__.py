"""Control laws, one small class per law in its own module of this package.

Rotation laws (eq. 7 and its variants) give the rotation error Psi, the sign sigma_s and, where
they can, an estimate of the heading error; translation laws (eq. 8 and its variants) give the
velocity along the baseline. A module that defines a subclass of :class:`RotationLaw` or
:class:`TranslationLaw` with a ``name`` is found here by itself: adding a law is adding a file.
"""

from __future__ import annotations

import importlib
import pkgutil

from .base import RotationLaw, TranslationLaw

_ROTATION: dict[str, type[RotationLaw]] = {}
_TRANSLATION: dict[str, type[TranslationLaw]] = {}


def _discover() -> None:
    for info in pkgutil.iter_modules(__path__):
        if info.name != "base":
            importlib.import_module(f"{__name__}.{info.name}")
    for cls in _subclasses(RotationLaw):
        if getattr(cls, "name", None):
            _ROTATION[getattr(cls, "name")] = cls
    for cls in _subclasses(TranslationLaw):
        if getattr(cls, "name", None):
            _TRANSLATION[getattr(cls, "name")] = cls


def _subclasses(root: type) -> list[type]:
    out: list[type] = []
    todo: list[type] = list(root.__subclasses__())
    while todo:
        c = todo.pop()
        out.append(c)
        todo.extend(c.__subclasses__())
    return out


def rotation_law(name: str) -> type[RotationLaw]:
    """The rotation law class called ``name`` (KeyError if there is none)."""
    return _ROTATION[name]


def translation_law(name: str) -> type[TranslationLaw]:
    """The translation law class called ``name`` (KeyError if there is none)."""
    return _TRANSLATION[name]


def rotation_law_names() -> tuple[str, ...]:
    return tuple(sorted(_ROTATION))


def translation_law_names() -> tuple[str, ...]:
    return tuple(sorted(_TRANSLATION))


_discover()

__all__ = [
    "RotationLaw",
    "TranslationLaw",
    "rotation_law",
    "translation_law",
    "rotation_law_names",
    "translation_law_names",
]
