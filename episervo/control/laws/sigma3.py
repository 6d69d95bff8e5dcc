"""Psi = sigma_3 of M on unit directions: about 0.85 |heading error| at any distance."""

from __future__ import annotations

from .base import CommandedSignLaw


class Sigma3Law(CommandedSignLaw):
    """As the paper's law, on sigma_3 instead of xi = sigma_3^2 / sigma_2, which grows as
    1 / sigma_2 near the goal (one gain cannot serve a whole run on xi)."""

    name = "sigma3"

    def psi(self, m) -> float:
        return m.sigma3_on_unit()
