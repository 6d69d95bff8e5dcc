"""Control laws, one small class per law in its own module of this package.

Rotation laws (eq. 7 and its variants) give the rotation error Psi, the sign sigma_s and, where
they can, an estimate of the heading error; translation laws (eq. 8 and its variants) give the
velocity along the baseline. :data:`ROTATION_LAW_CLASSES` and :data:`TRANSLATION_LAW_CLASSES`
list every law's class: adding a law is adding its module and its class there; the
configuration's choices (``rotation_law``, ``translation_law``) are their ``name``s.
"""

from __future__ import annotations

from .base import RotationLaw, TranslationLaw
from .eq8 import Eq8Law
from .newton import NewtonLaw
from .sigma3 import Sigma3Law
from .signed import SignedLaw
from .xi import XiLaw

#: every rotation law's class (eq. 7 and its variants)
ROTATION_LAW_CLASSES: tuple[type[RotationLaw], ...] = (NewtonLaw, Sigma3Law, XiLaw)
#: every translation law's class (eq. 8 and its variants)
TRANSLATION_LAW_CLASSES: tuple[type[TranslationLaw], ...] = (Eq8Law, SignedLaw)

_ROTATION: dict[str, type[RotationLaw]] = {cls.name: cls for cls in ROTATION_LAW_CLASSES}
_TRANSLATION: dict[str, type[TranslationLaw]] = {cls.name: cls for cls in TRANSLATION_LAW_CLASSES}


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


__all__ = [
    "ROTATION_LAW_CLASSES",
    "TRANSLATION_LAW_CLASSES",
    "RotationLaw",
    "TranslationLaw",
    "rotation_law",
    "translation_law",
    "rotation_law_names",
    "translation_law_names",
]
