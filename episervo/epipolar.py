"""Two-view epipolar geometry of central panoramic cameras (paper Sec. II-A).

Views: {d} desired and {a} actual, both mirror frames. A scene point seen at mirror points
xd (desired) and xa (actual) satisfies ``xd^T E xa = 0`` (eq. 1) with ``E = t^ R`` (eq. 3),
where ``X_d = R X_a + t``: R (3, 3) is the actual frame's orientation in the desired frame and
t (3,) the actual focus's position in the desired frame, metres.
"""

from __future__ import annotations

import numpy as np

from .checks import check_matrix, check_points3, check_same_length
from .errors import InputError
from .frames import skew


def essential_from_motion(R, t) -> np.ndarray:
    """(3, 3) essential matrix ``E = t^ R`` (eq. 3) for ``X_d = R X_a + t``."""
    R = check_matrix(R, "R", (3, 3))
    t = check_matrix(t, "t", (3,))
    return skew(t) @ R


def epipoles(E) -> tuple[np.ndarray, np.ndarray]:
    """Unit mirror-epipole directions ``(c_d, c_a)`` of an essential matrix.

    c_d (3,), desired frame: the null space of E^T, along the baseline (+/- t).
    c_a (3,), actual frame: the null space of E, along +/- R^T t.
    Each is defined up to sign: the two mirror epipoles of a view are ``+c`` and ``-c``
    scaled onto the mirror (see :func:`episervo.biconic.epipole_pixels`).
    """
    E = check_matrix(E, "E", (3, 3))
    U, _, Vt = np.linalg.svd(E)
    return U[:, 2].copy(), Vt[2].copy()


def estimate_essential(xd, xa, *, planar: bool = False) -> np.ndarray:
    """Linear estimate of E from (N, 3) corresponding mirror points.

    Points are normalised to unit directions (the sphere). General motion (N >= 8): rows
    ``kron(xd, xa)`` are stacked, the null vector taken and projected to the essential manifold
    (two equal singular values, one zero). ``planar=True`` (motion on the floor, mirror axis
    vertical, N >= 4): E = t^ Rz(theta) with t = (tx, ty, 0) has only four non-zero entries
    ``[[0, 0, p], [0, 0, q], [r, w, 0]]``, estimated linearly and balanced so that
    |(p, q)| = |(r, w)|.

    Returns E (3, 3) with unit Frobenius norm, defined up to sign.
    """
    xd = check_points3(xd, "xd")
    xa = check_points3(xa, "xa")
    check_same_length(xd, xa, "xd", "xa")
    n_min = 4 if planar else 8
    if xd.shape[0] < n_min:
        raise InputError("xd/xa", f">= {n_min} correspondences", xd.shape[0])
    ud = xd / np.linalg.norm(xd, axis=1, keepdims=True)
    ua = xa / np.linalg.norm(xa, axis=1, keepdims=True)
    if planar:
        return _estimate_planar(ud, ua)
    A = (ud[:, :, None] * ua[:, None, :]).reshape(-1, 9)
    _, _, Vt = np.linalg.svd(A, full_matrices=False)
    E = Vt[-1].reshape(3, 3)
    U, S, Vt = np.linalg.svd(E)
    s = 0.5 * (S[0] + S[1])
    E = U @ np.diag([s, s, 0.0]) @ Vt
    return E / np.linalg.norm(E)


def _estimate_planar(ud: np.ndarray, ua: np.ndarray) -> np.ndarray:
    # Planar motion: R = Rz(th), t = (tx, ty, 0). E = t^ R has entries
    #   E = [[0, 0, ty], [0, 0, -tx], [-ty c + tx s, ty s + tx c, 0]]
    #     = [[0, 0, p], [0, 0, q], [r, w, 0]]: 4 unknowns, linear in (p, q, r, w).
    A = np.stack(
        [ud[:, 0] * ua[:, 2], ud[:, 1] * ua[:, 2], ud[:, 2] * ua[:, 0], ud[:, 2] * ua[:, 1]], axis=1
    )
    _, _, Vt = np.linalg.svd(A, full_matrices=False)
    p, q, r, w = Vt[-1]
    n1, n2 = np.hypot(p, q), np.hypot(r, w)
    if n1 > 0 and n2 > 0:  # the exact planar E has |(p, q)| = |(r, w)| = |t|
        g = np.sqrt(n2 / n1)
        p, q, r, w = p * g, q * g, r / g, w / g
    E = np.array([[0.0, 0.0, p], [0.0, 0.0, q], [r, w, 0.0]])
    return E / np.linalg.norm(E)


def _planar_two_point(ud: np.ndarray, ua: np.ndarray) -> list[np.ndarray]:
    # Minimal planar solver. With t = (cos phi, sin phi, 0) and psi = theta - phi the entries
    # are (p, q, r, w) = (sin phi, -cos phi, sin psi, cos psi): x = (p, q, r, w) lies in the
    # 2-D null space of the two pairs' rows, x = a n1 + b n2, with |(p, q)| = |(r, w)| = 1.
    # The equal norms give a homogeneous quadratic in (a, b): at most two E (up to sign).
    A = np.stack(
        [ud[:, 0] * ua[:, 2], ud[:, 1] * ua[:, 2], ud[:, 2] * ua[:, 0], ud[:, 2] * ua[:, 1]], axis=1
    )
    _, _, Vt = np.linalg.svd(A, full_matrices=True)
    n1, n2 = Vt[2], Vt[3]
    # |P x|^2 - |Q x|^2 = 0 with P the first two entries, Q the last two
    d = np.array([1.0, 1.0, -1.0, -1.0])
    c2, c1, c0 = (n1 * n1 * d).sum(), 2.0 * (n1 * n2 * d).sum(), (n2 * n2 * d).sum()
    if abs(c2) < 1e-12:
        roots = [-c0 / c1] if abs(c1) > 1e-12 else []
        xs = [r * n1 + n2 for r in roots]
        if abs(c1) > 1e-12:
            xs.append(n1)  # a root at infinity: b = 0
    else:
        disc = c1 * c1 - 4.0 * c2 * c0
        if disc < 0:
            return []
        sq = np.sqrt(disc)
        xs = [((-c1 + sq) / (2 * c2)) * n1 + n2, ((-c1 - sq) / (2 * c2)) * n1 + n2]
    out = []
    for p, q, r, w in xs:
        E = np.array([[0.0, 0.0, p], [0.0, 0.0, q], [r, w, 0.0]])
        nrm = np.linalg.norm(E)
        if nrm > 0 and np.isfinite(nrm):
            out.append(E / nrm)
    return out


def symmetric_epipolar_error(E: np.ndarray, ud: np.ndarray, ua: np.ndarray) -> np.ndarray:
    """(N,) larger of the two angular distances, radians: ud from the plane E ua, and ua from
    the plane E^T ud. ud, ua: (N, 3) unit directions."""
    nd = ua @ E.T
    na = ud @ E
    r = np.einsum("ij,ij->i", ud, nd)
    with np.errstate(invalid="ignore", divide="ignore"):
        e1 = np.abs(r) / np.linalg.norm(nd, axis=1)
        e2 = np.abs(r) / np.linalg.norm(na, axis=1)
    return np.nan_to_num(np.maximum(e1, e2), nan=np.inf)


def ransac_samples_needed(inlier_share: float, sample_size: int, confidence: float) -> int:
    """Samples after which a sample of ``sample_size`` inliers has been drawn with probability
    ``confidence``, when a share ``inlier_share`` of the pairs are inliers."""
    good = inlier_share**sample_size
    if good >= 1.0:
        return 1
    if good <= 0.0:
        return 1 << 30
    return int(np.ceil(np.log(1.0 - confidence) / np.log1p(-good)))


def ransac_essential(
    xd,
    xa,
    *,
    threshold_rad: float = 4e-3,
    planar: bool = True,
    iterations: int = 2000,
    rng: np.random.Generator | None = None,
    min_inliers: int = 8,
    confidence: float = 0.999,
) -> tuple[np.ndarray | None, np.ndarray]:
    """Robust E from (N, 3) mirror points with outliers.

    Samples minimal sets (2 pairs planar: the planar E has two degrees of freedom, solved in
    closed form; 8 general), fits :func:`estimate_essential`, counts pairs whose
    :func:`symmetric_epipolar_error` is below ``threshold_rad`` and refits on the best
    consensus. The number of samples adapts to the best inlier share so far (stop once a clean
    sample has been drawn with probability ``confidence``); ``iterations`` bounds it. Returns
    (E or None, (N,) bool inlier mask); None when fewer than ``min_inliers`` agree. ``rng``
    makes it repeatable.
    """
    xd = check_points3(xd, "xd")
    xa = check_points3(xa, "xa")
    check_same_length(xd, xa, "xd", "xa")
    n = xd.shape[0]
    k = 2 if planar else 8
    none = np.zeros(n, dtype=bool)
    if n < max(k, min_inliers):
        return None, none
    rng = rng or np.random.default_rng(0)
    ud = xd / np.linalg.norm(xd, axis=1, keepdims=True)
    ua = xa / np.linalg.norm(xa, axis=1, keepdims=True)
    fit = _estimate_planar if planar else estimate_essential
    best, best_count = none, 0
    needed, i = iterations, 0
    while i < min(needed, iterations):
        i += 1
        idx = rng.choice(n, k, replace=False)
        for E in _planar_two_point(ud[idx], ua[idx]) if planar else [fit(ud[idx], ua[idx])]:
            inl = symmetric_epipolar_error(E, ud, ua) < threshold_rad
            c = int(np.count_nonzero(inl))
            if c > best_count:
                best, best_count = inl, c
                needed = ransac_samples_needed(c / n, k, confidence)
    if best_count < min_inliers:
        return None, none
    E = fit(ud[best], ua[best])
    inl = symmetric_epipolar_error(E, ud, ua) < threshold_rad
    if np.count_nonzero(inl) < min_inliers:
        return None, none
    return E, inl
