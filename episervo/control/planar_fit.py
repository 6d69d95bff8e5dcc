"""The small planar motion between the views, by least squares and with no epipole.

Its model matrix depends on the desired directions alone, which stay the same from frame to
frame while the tracked set does: :class:`PlanarFit` builds it (and its covariance) once for a
set of desired directions and solves each frame's current view against it, and
:class:`PlanarFits` keeps the fits of the last few sets, found again by their exact bytes, so
a frame gives the same numbers as a fit built afresh.
"""

from __future__ import annotations

import numpy as np


class PlanarFit:
    """The planar-motion model of a set of desired directions (see :func:`planar_motion`).

    ud: (n, 3) desired unit directions (a private copy). cov: (3, 3) covariance of
    (dpsi, tau) per unit noise variance; tau_var_max: the largest eigenvalue of its tau block;
    var: (3,) its diagonal (dpsi, tau x, tau y).
    """

    __slots__ = ("ud", "key", "_J", "cov", "tau_var_max", "var")

    def __init__(self, ud: np.ndarray, key: bytes | None = None):
        ud = np.array(ud, dtype=np.float64, order="C")
        n = len(ud)
        J = np.empty((n, 3, 3))
        J[:, :, 0] = np.column_stack([-ud[:, 1], ud[:, 0], np.zeros(n)])  # z x u (tangent)
        ex = np.zeros((n, 3))
        ex[:, 0] = 1.0
        ey = np.zeros((n, 3))
        ey[:, 1] = 1.0
        J[:, :, 1] = ex - ud[:, [0]] * ud
        J[:, :, 2] = ey - ud[:, [1]] * ud
        N = np.einsum("nki,nkj->ij", J, J)
        self.ud, self._J = ud, J
        self.key = ud.tobytes() if key is None else key
        self.cov = np.linalg.pinv(N)  # degenerate geometry (all pairs on one circle): no raise
        self.tau_var_max = float(np.max(np.linalg.eigvalsh(self.cov[1:, 1:])))
        self.var = np.diag(self.cov).copy()

    def solve(self, ua: np.ndarray) -> tuple[float, np.ndarray]:
        """(dpsi radians, tau (2,) radians) of the (n, 3) current directions ``ua``."""
        ud = self.ud
        dv = ua - ud
        proj = dv - np.einsum("ij,ij->i", ud, dv)[:, None] * ud  # tangent part
        rhs = np.einsum("nki,nk->i", self._J, proj)
        p = self.cov @ rhs
        return -float(p[0]), -p[1:]


def planar_motion(ud: np.ndarray, ua: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares small planar motion between the views: (dpsi, tau, cov).

    ud, ua: (n, 3) unit directions (ua derotated by the heading estimate in use). Near the
    goal a residual rotation dpsi about the axis and a planar translation t move direction i
    by about -dpsi (z x u_i) - (I - u_i u_i^T) t / rho_i. With one common inverse depth kappa
    the model is linear in (dpsi, tau = kappa t): three unknowns for all pairs, no epipole,
    so it still holds where the common line is lost in the noise, and tau is zero only at the
    goal. dpsi: radians, to add to the heading estimate; tau: (2,) radians, robot-frame x, y;
    cov: (3, 3) covariance of (dpsi, tau) per unit noise variance (multiply by noise^2).
    """
    fit = PlanarFit(ud)
    dpsi, tau = fit.solve(ua)
    return dpsi, tau, fit.cov


class PlanarFits:
    """The :class:`PlanarFit` of the last ``size`` sets of desired directions, newest first.

    :meth:`of` returns the fit of ``ud``, reusing one whose directions have the same bytes
    (the same floats, so the same fit) and building it otherwise.
    """

    def __init__(self, size: int = 2):
        self.size = size
        self._fits: list[PlanarFit] = []

    def of(self, ud: np.ndarray) -> PlanarFit:
        key = np.ascontiguousarray(ud, dtype=np.float64).tobytes()
        for i, fit in enumerate(self._fits):
            if fit.key == key and fit.ud.shape == ud.shape:
                if i:
                    self._fits.insert(0, self._fits.pop(i))
                return fit
        fit = PlanarFit(ud, key)
        self._fits = [fit, *self._fits[: self.size - 1]]
        return fit


__all__ = ["PlanarFit", "PlanarFits", "planar_motion"]
