"""One frame's measurement: the pairs back-projected once, M, xi and what the laws read of it.

Built once per controller step from already-checked (N, 2) pixel arrays; every phase and law
reads the same object, and the costly parts (the common line, the virtual rotations, sigma_3 on
unit directions) are computed on first use and cached.
"""

from __future__ import annotations

import math

import numpy as np

from ..biconic import (
    biconic_normals,
    measure_normals,
    newton_heading,
    singular_values,
    summed_azimuth_difference,
    unit,
    xi_from_singular_values,
)
from ..camera.model import Camera


class Measurement:
    """The pairs of one frame and the auto-epipolar measure of them.

    md, ma: (n, 2) desired and current pixels of the usable pairs (rows with NaN or outside the
    mirror dropped; ``ok`` (N,) marks the kept input rows). xd, xa: (n, 3) mirror points,
    metres; ud, ua: (n, 3) unit directions, mirror frame. xi, sigma: eq. (5) and the (3,)
    singular values of M, on unit directions or mirror points (``xi_on``). l: (3,) common line.
    """

    __slots__ = (
        "md",
        "ma",
        "ud",
        "ua",
        "xd",
        "xa",
        "n",
        "n_rejected",
        "ok",
        "xi",
        "sigma",
        "xi_on",
        "_l",
        "_sigma3_unit",
        "_newton",
        "_phi",
    )

    def __init__(
        self,
        camera: Camera,
        md: np.ndarray,
        ma: np.ndarray,
        xi_on: str,
        need_l: bool = True,
    ):
        N = len(md)
        x = camera._back_project(np.concatenate([md, ma]))  # one pass for both views
        ok = np.isfinite(x[:N, 0]) & np.isfinite(x[N:, 0])
        self.n = int(np.count_nonzero(ok))
        self.n_rejected = N - self.n
        self.ok = ok
        if self.n < N:
            x = np.concatenate([x[:N][ok], x[N:][ok]])
            md, ma = md[ok], ma[ok]
        self.md, self.ma = md, ma
        n = self.n
        u = unit(x)
        self.xd, self.xa = x[:n], x[n:]
        self.ud, self.ua = u[:n], u[n:]
        self.xi_on = xi_on
        self._newton: tuple[float, float] | None = None
        self._phi: float | None = None
        self._l: np.ndarray | None = None
        self._sigma3_unit: float | None = None
        if n < 3:
            self.xi, self.sigma = math.nan, np.full(3, np.nan)
            self._l = np.full(3, np.nan)
            self._sigma3_unit = math.nan
            return
        M = self._M()
        if need_l:
            ae = measure_normals(M)
            self.sigma, self._l = ae.sigma, ae.l
        else:  # the caller reads l from another matrix: values only
            self.sigma = singular_values(M)
        self.xi = xi_from_singular_values(self.sigma)
        if xi_on == "unit":
            self._sigma3_unit = float(self.sigma[2])

    @property
    def d(self) -> np.ndarray:
        """(n, 3) desired points as xi is measured on them (unit directions or mirror points)."""
        return self.xd if self.xi_on == "mirror" else self.ud

    @property
    def a(self) -> np.ndarray:
        """(n, 3) current points as xi is measured on them."""
        return self.xa if self.xi_on == "mirror" else self.ua

    def _M(self) -> np.ndarray:
        return biconic_normals(self.d, self.a)

    @property
    def l(self) -> np.ndarray:
        """(3,) common line: right singular vector of sigma_3 (computed on first use)."""
        if self._l is None:
            self._l = measure_normals(self._M()).l
        return self._l

    def sigma3_on_unit(self) -> float:
        """sigma_3 of M built on unit directions (whatever ``xi_on`` is)."""
        if self._sigma3_unit is None:
            self._sigma3_unit = float(singular_values(biconic_normals(self.ud, self.ua))[2])
        return self._sigma3_unit

    def newton_heading(self, step: float) -> tuple[float, float]:
        """(sign of d xi / d theta, Newton step to the minimum of xi, radians), from virtual
        rotations of the current view (:func:`episervo.biconic.newton_heading`); cached."""
        if self._newton is None:
            self._newton = newton_heading(self.d, self.a, self.xi, step)
        return self._newton

    def phi(self, camera: Camera) -> float:
        """The summed azimuth difference phi of the pairs, radians (cached)."""
        if self._phi is None:
            self._phi = summed_azimuth_difference(camera, self.md, self.ma)
        return self._phi
