"""The paper's rotation law: Psi = xi (eq. 5), sigma_s from the last commanded rotation."""

from __future__ import annotations

from .base import CommandedSignLaw


class XiLaw(CommandedSignLaw):
    """eq. (7) exactly: omega = -alpha sign(d xi / d theta) xi."""

    name = "xi"

    def psi(self, m) -> float:
        return m.xi
