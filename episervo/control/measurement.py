"""One frame's measurement: the pairs back-projected once, M, xi and what the laws read of it.

Built once per controller step from already-checked (N, 2) pixel arrays; every phase and law
reads the same object, and the costly parts (the common line, the virtual rotations, sigma_3 on
unit directions) are computed on first use and cached. The desired view's half of the
back-projection depends on the desired pixels alone, which stay the same from frame to frame:
:class:`DesiredView` keeps it, found again by the pixels' exact bytes.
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
    virtual_normals,
    xi_from_singular_values,
)
from ..camera.model import Camera


class DesiredView:
    """The back-projection of the last desired pixels seen, kept from frame to frame.

    :meth:`of` gives, for (N, 2) desired pixels md, (x, u, ok): (N, 3) mirror points, their
    (N, 3) unit directions and (N,) whether each is finite -- the rows that back-projecting
    the pixels afresh gives, for a camera whose back-projection computes each row on its own
    (``_rowwise_back_project``; so it does not matter which other rows were back-projected
    with it). The arrays are read-only: they serve every frame with the same desired pixels.
    """

    __slots__ = ("_camera", "_key", "_value")

    def __init__(self) -> None:
        self._camera: Camera | None = None
        self._key = b""
        self._value: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def of(self, camera: Camera, md: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        key = md.tobytes()
        if self._value is not None and self._camera is camera and self._key == key:
            return self._value
        x = camera._back_project(md)
        u = unit(x)
        ok = np.isfinite(x[:, 0])
        for a in (x, u, ok):
            a.flags.writeable = False
        self._camera, self._key, self._value = camera, key, (x, u, ok)
        return self._value


class Measurement:
    """The pairs of one frame and the auto-epipolar measure of them.

    md, ma: (n, 2) desired and current pixels of the usable pairs (rows with NaN or outside the
    mirror dropped; ``ok`` (N,) marks the kept input rows). xd, xa: (n, 3) mirror points,
    metres; ud, ua: (n, 3) unit directions, mirror frame. xi, sigma: eq. (5) and the (3,)
    singular values of M, on unit directions or mirror points (``xi_on``). l: (3,) common line.
    need_l: whether the phase reads l (else M's singular values alone are computed);
    virtual_step: the virtual rotation, radians, at which the phase will ask
    :meth:`newton_heading` (its normals are then decomposed with M's, in one call), or None.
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
        "_xi_virtual",
        "_phi",
    )

    def __init__(
        self,
        camera: Camera,
        md: np.ndarray,
        ma: np.ndarray,
        xi_on: str,
        need_l: bool = True,
        desired: DesiredView | None = None,
        virtual_step: float | None = None,
    ):
        N = len(md)
        if camera._rowwise_back_project:
            xd, ud, okd = (desired or DesiredView()).of(camera, md)
            xa = camera._back_project(ma)
            ua = unit(xa)
        else:  # one pass for both views, as the rows' last bits depend on the batch
            x = camera._back_project(np.concatenate([md, ma]))
            u = unit(x)
            xd, xa, ud, ua = x[:N], x[N:], u[:N], u[N:]
            okd = np.isfinite(xd[:, 0])
        ok = okd & np.isfinite(xa[:, 0])
        self.n = int(np.count_nonzero(ok))
        self.n_rejected = N - self.n
        self.ok = ok
        if self.n < N:
            xd, xa, ud, ua = xd[ok], xa[ok], ud[ok], ua[ok]
            md, ma = md[ok], ma[ok]
        self.md, self.ma = md, ma
        n = self.n
        self.xd, self.xa = xd, xa
        self.ud, self.ua = ud, ua
        self.xi_on = xi_on
        self._newton: tuple[float, float] | None = None
        self._xi_virtual: tuple[float, float, float] | None = None
        self._phi: float | None = None
        self._l: np.ndarray | None = None
        self._sigma3_unit: float | None = None
        if n < 3:
            self.xi, self.sigma = math.nan, np.full(3, np.nan)
            self._l = np.full(3, np.nan)
            self._sigma3_unit = math.nan
            return
        if need_l:
            ae = measure_normals(self._M())
            self.sigma, self._l = ae.sigma, ae.l
        elif virtual_step is not None:  # values only, with the virtual rotations': one call
            M3 = virtual_normals(self.d, self.a, virtual_step, with_view=True)
            S3 = np.linalg.svd(M3, compute_uv=False)
            self.sigma = S3[0]
            xi_plus, xi_minus = xi_from_singular_values(S3[1]), xi_from_singular_values(S3[2])
            self._xi_virtual = (virtual_step, xi_plus, xi_minus)
        else:  # the caller reads l from another matrix: values only
            self.sigma = singular_values(self._M())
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
            v = self._xi_virtual
            xi_virtual = (v[1], v[2]) if v is not None and v[0] == step else None
            self._newton = newton_heading(self.d, self.a, self.xi, step, xi_virtual=xi_virtual)
        return self._newton

    def phi(self, camera: Camera) -> float:
        """The summed azimuth difference phi of the pairs, radians (cached)."""
        if self._phi is None:
            self._phi = summed_azimuth_difference(camera, self.md, self.ma)
        return self._phi
