"""Bi-osculating conics and the auto-epipolar measure (paper Sec. III).

Overlay the desired and current images and back-project both onto one mirror: a pair of
corresponding points (xd, xa) spans the plane psi with normal ``n = xd x xa``; its intersection
with the mirror is the pair's *bi-osculating conic* (bi-conic). Stacking the normals gives
``M = [xd_1 x xa_1, ..., xd_N x xa_N]^T`` (N, 3). When the two views differ by a pure
translation, every plane contains the baseline, M has rank 2 and the bi-conics meet in the two
epipoles; the paper measures this with ``xi = sigma_3^2 / sigma_2`` (eq. 5) of M's singular
values and the common line l is the right singular vector of sigma_3.

Which points enter M. The paper uses mirror points. Their norm changes about tenfold between the
mirror's vertex and its rim, so features near the rim weigh more and xi carries units of
metres squared that scale with the mirror's size (FIELD-NOTES: about 1e4 smaller than on unit
directions for a 4 cm mirror). episervo uses *unit directions* by default (``on="unit"``): each
feature weighs the same, xi is dimensionless and the controller's thresholds carry over between
mirrors. ``on="mirror"`` gives the paper's exact quantity. Both have the same zero set (scaling
the rows of M does not change its rank), so the auto-epipolar condition is the same.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .camera.model import Camera
from .checks import check_points3, check_same_length
from .errors import InputError
from .frames import rot_z, wrap_angle

MEASURE_POINTS = ("unit", "mirror")


@dataclass(frozen=True)
class AutoEpipolar:
    """The auto-epipolar measure of a set of pairs.

    xi: sigma_3^2 / sigma_2 (eq. 5); dimensionless on unit directions, metres^2 on mirror points.
    sigma: (3,) singular values of M, descending. l: (3,) unit common line (right singular
    vector of sigma_3), in the overlaid mirror frame, sign arbitrary. n: number of pairs.
    """

    xi: float
    sigma: np.ndarray
    l: np.ndarray
    n: int


def unit(v: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 3) rows scaled to unit norm (zero rows become NaN)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / np.sqrt(np.einsum("ij,ij->i", v, v))[:, None]


def cross_rows(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Row-wise cross product of two (..., 3) arrays that broadcast (np.cross costs ~10x more
    on small N); written into ``out`` if given."""
    if out is None:
        out = (
            np.empty_like(a)
            if a.shape == b.shape
            else np.empty(np.broadcast_shapes(a.shape, b.shape))
        )
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def biconic_normals(xd: np.ndarray, xa: np.ndarray) -> np.ndarray:
    """(N, 3) normals ``xd_i x xa_i`` of the bi-conic planes: the rows of M."""
    return cross_rows(xd, xa)


def xi_from_singular_values(sigma: np.ndarray) -> float:
    """xi = sigma_3^2 / sigma_2 (eq. 5); 0 when sigma_2 == 0 (all pairs coincide)."""
    return float(sigma[2] ** 2 / sigma[1]) if sigma[1] > 0 else 0.0


def singular_values(M: np.ndarray) -> np.ndarray:
    """(3,) singular values of an (N, 3) matrix M, descending (no vectors: cheaper)."""
    return np.linalg.svd(M, compute_uv=False)


def measure_normals(M: np.ndarray) -> AutoEpipolar:
    """Auto-epipolar measure of an already-built, finite (N, 3) matrix M, N >= 3."""
    _, S, Vt = np.linalg.svd(M, full_matrices=False)
    return AutoEpipolar(xi=xi_from_singular_values(S), sigma=S, l=Vt[2].copy(), n=M.shape[0])


def common_line(M: np.ndarray) -> np.ndarray:
    """(3,) the common line of a finite (N, 3) matrix M, N >= 3: :func:`measure_normals`'s l
    without the rest of the measure."""
    return np.linalg.svd(M, full_matrices=False)[2][2].copy()


def auto_epipolar(xd, xa, *, on: str = "unit") -> AutoEpipolar:
    """Auto-epipolar measure of (N, 3) desired and current mirror points (N >= 3).

    ``on="unit"`` (default) normalises both to unit directions first; ``on="mirror"`` uses the
    points as given (the paper's definition). Raises InputError on bad shapes or NaN.
    """
    if on not in MEASURE_POINTS:
        raise InputError("on", f"one of {MEASURE_POINTS}", on)
    xd = check_points3(xd, "xd")
    xa = check_points3(xa, "xa")
    check_same_length(xd, xa, "xd", "xa")
    if xd.shape[0] < 3:
        raise InputError("xd/xa", ">= 3 pairs", xd.shape[0])
    if on == "unit":
        xd, xa = unit(xd), unit(xa)
    return measure_normals(biconic_normals(xd, xa))


def xi_under_rotation(ud: np.ndarray, ua: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """xi of the pairs (ud, Rz(psi) ua) for every angle in ``psi`` (K,), radians -> (K,).

    ud, ua: (N, 3) unit directions. Rotating the current view about the mirror axis is exactly
    what a rotation of the robot does to it, so the minimum over psi sits at the heading error
    theta_actual - theta_desired (for planar motion). Computed for all angles at once through
    the 3x3 Gram matrix ``M(psi)^T M(psi)``, whose entries are trigonometric polynomials of psi;
    its eigenvalues (closed form, :func:`sym3_eigvals`) are the squared singular values, to
    about 1e-16 of the largest: enough for a scan; use :func:`auto_epipolar` for the precise
    value at one angle.
    """
    # Rz(psi) a = cos(psi) A a + sin(psi) B a + C a, with A = diag(1,1,0), C = diag(0,0,1)
    # and B the 90-degree rotation of the xy part; so row i of M(psi) is
    # cos(psi) n1_i + sin(psi) n2_i + n3_i and M^T M = sum_jk b_j b_k N_j^T N_k, b = (c, s, 1).
    return _xi_from_rotation_gram(_rotation_gram(ud, ua), psi)


def _rotation_gram(ud: np.ndarray, ua: np.ndarray) -> np.ndarray:
    """(9, 9) coefficients of M(psi)^T M(psi) in the products of b = (cos, sin, 1)."""
    zero = np.zeros(len(ua))
    Aa = np.column_stack([ua[:, 0], ua[:, 1], zero])
    Ba = np.column_stack([-ua[:, 1], ua[:, 0], zero])
    Ca = np.column_stack([zero, zero, ua[:, 2]])
    F = np.concatenate([cross_rows(ud, Aa), cross_rows(ud, Ba), cross_rows(ud, Ca)], axis=1)
    # F (N, 9) holds n1 | n2 | n3; F^T F indexed [(j, p), (l, q)] -> [(j, l), (p, q)]
    return (F.T @ F).reshape(3, 3, 3, 3).transpose(0, 2, 1, 3).reshape(9, 9)


def _xi_from_rotation_gram(G: np.ndarray, psi: np.ndarray) -> np.ndarray:
    basis = np.stack([np.cos(psi), np.sin(psi), np.ones_like(psi)], axis=1)  # (K, 3)
    W = (basis[:, :, None] * basis[:, None, :]).reshape(-1, 9)
    Gpsi = (W @ G).reshape(-1, 3, 3)
    lam = sym3_eigvals(0.5 * (Gpsi + Gpsi.transpose(0, 2, 1)))
    l2, l3 = np.maximum(lam[:, 1], 0.0), np.maximum(lam[:, 2], 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(l2 > 0, l3 / np.sqrt(l2), 0.0)


def sym3_eigvals(A: np.ndarray) -> np.ndarray:
    """(K, 3, 3) symmetric matrices -> (K, 3) eigenvalues, descending (closed form, Smith 1961).

    About 5x faster than ``np.linalg.eigvalsh`` on small batches; absolute error about
    1e-16 times the largest eigenvalue, enough for scans (not for values at machine zero).
    """
    a00, a11, a22 = A[:, 0, 0], A[:, 1, 1], A[:, 2, 2]
    a01, a02, a12 = A[:, 0, 1], A[:, 0, 2], A[:, 1, 2]
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    det = (
        b00 * (b11 * b22 - a12 * a12)
        - a01 * (a01 * b22 - a12 * a02)
        + a02 * (a01 * a12 - b11 * a02)
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(p > 0, det / (2.0 * p**3), 0.0)
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3.0
    l1 = q + 2.0 * p * np.cos(phi)
    l3 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return np.stack([l1, 3.0 * q - l1 - l3, l3], axis=1)


def heading_from_rotation_scan(
    ud: np.ndarray,
    ua: np.ndarray,
    steps: int = 360,
    window: float = np.pi,
    *,
    near: float | None = None,
    spread: float = 0.5 * np.pi,
) -> float:
    """Heading error theta_actual - theta_desired, radians in (-pi, pi], that minimises
    :func:`xi_under_rotation` over ``steps`` angles in [-window, window) refined by a
    parabola. near: only the angles within ``spread`` of this heading (radians, e.g. the
    :func:`heading_from_azimuths` estimate) compete: xi has a second minimum near the half
    turn, which a wrong calibration can make the deeper one."""
    psi = np.linspace(-window, window, steps, endpoint=False)
    x = _xi_from_rotation_gram(_rotation_gram(ud, ua), psi)
    if near is not None:
        x = np.where(np.abs(wrap_angle(psi - near)) <= spread, x, np.inf)
    k = int(np.argmin(x))
    n = len(psi)
    full_circle = window >= np.pi
    if not full_circle:
        k = min(max(k, 1), n - 2)
    y0, y1, y2 = x[(k - 1) % n], x[k], x[(k + 1) % n]
    den = y0 - 2 * y1 + y2
    # (no refinement at the edge of a kept half circle: a neighbour left out is inf)
    off = 0.5 * (y0 - y2) / den if den > 0 and math.isfinite(den) else 0.0
    best = psi[k] + float(np.clip(off, -1, 1)) * (psi[1] - psi[0])
    return float(wrap_angle(best))


def rotate_about_axis(a: np.ndarray, psi: float) -> np.ndarray:
    """(N, 3) directions rotated by ``psi`` radians about the mirror axis (+z)."""
    c, s = np.cos(psi), np.sin(psi)
    a0, a1 = a[:, 0], a[:, 1]
    out = np.empty_like(a)
    out[:, 0] = c * a0 - s * a1
    out[:, 1] = s * a0 + c * a1
    out[:, 2] = a[:, 2]
    return out


def newton_heading(
    d: np.ndarray,
    a: np.ndarray,
    xi0: float,
    step: float,
    convex_ratio: float = 0.35,
    scan_steps: int = 141,
    scan_window: float = 0.35,
    *,
    xi_virtual: tuple[float, float] | None = None,
) -> tuple[float, float]:
    """(sign of d xi / d theta, |Newton step| to the minimum of xi), from virtual rotations.

    d, a: (N, 3) desired and current points (unit directions or mirror points, as xi0 was
    measured); xi0: xi of the pairs as they are; step: virtual rotation, radians.
    Rotating the robot by +s rotates the current view by -s about the mirror axis, so
    xi(theta + s) = xi of (d, Rz(-s) a). The Newton step |xi'/xi''| (radians) estimates
    |theta - theta_min|. Where xi is not locally convex at this scale (noise, or far from the
    minimum) the minimum of a local :func:`heading_from_rotation_scan` is taken instead.
    xi_virtual: (xi(theta + s), xi(theta - s)) if the caller has them already (the singular
    values of :func:`virtual_normals`).
    """
    if xi_virtual is None:
        S2 = np.linalg.svd(virtual_normals(d, a, step), compute_uv=False)  # (2, 3), one call
        xi_virtual = xi_from_singular_values(S2[0]), xi_from_singular_values(S2[1])
    f_plus, f_minus = xi_virtual
    d1 = (f_plus - f_minus) / (2.0 * step)
    d2 = (f_plus - 2.0 * xi0 + f_minus) / (step * step)
    if d2 > 0 and abs(d1) / d2 < convex_ratio:
        return (1.0 if d1 >= 0 else -1.0), abs(d1) / d2
    h = heading_from_rotation_scan(unit(d), unit(a), scan_steps, window=scan_window)
    return (1.0 if h >= 0 else -1.0), abs(h)


def virtual_normals(
    d: np.ndarray, a: np.ndarray, step: float, *, with_view: bool = False
) -> np.ndarray:
    """(2, N, 3) normals of the pairs (d, Rz(-step) a) and (d, Rz(+step) a): M of the views
    as a rotation of the robot by +step and by -step would make them (see
    :func:`newton_heading`); ``with_view``: (3, N, 3), M of (d, a) itself first."""
    back, ahead = _virtual_rotations(step)
    k = 1 if with_view else 0
    rotated = np.empty((2 + k, *a.shape))
    if with_view:
        rotated[0] = a
    rotated[k] = a @ back
    rotated[k + 1] = a @ ahead
    return cross_rows(d, rotated, out=np.empty_like(rotated))


@functools.lru_cache(maxsize=8)
def _virtual_rotations(step: float) -> tuple[np.ndarray, np.ndarray]:
    """(rot_z(-step).T, rot_z(step).T), read-only: a row of ``a @ R`` is that row rotated
    by -step and +step about the mirror axis (the same matrices every frame)."""
    back, ahead = rot_z(-step).T, rot_z(step).T
    back.flags.writeable = ahead.flags.writeable = False
    return back, ahead


def baseline_components(
    ud: np.ndarray, ua: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each pair's displacement split along and across its epipolar great circle.

    ud, ua: (N, 3) unit directions of the desired and current (derotated) views; c: (3,) unit
    epipole direction. For each pair, g_i = c - (c . ud_i) ud_i is the tangent at ud_i toward
    c and h_i = ud_i x c the normal of the great circle through ud_i and c; both have norm
    sin(angle(ud_i, c)). Returns (along, across, sin): (N,) components of ua_i - ud_i, radians,
    along g_i (positive toward c) and along h_i, and (N,) the sines.

    In pure translation with the current camera at +lambda c from the desired one, a point at
    distance rho_i moves by about -lambda g_i / rho_i: along_i = -lambda sin_i / rho_i and
    across_i = 0 but for noise. So ``across`` measures the noise floor, and ``along`` the signed
    distance to the goal, with no absolute value to bias it.
    """
    g = c - (ud @ c)[:, None] * ud
    sin = np.sqrt(np.einsum("ij,ij->i", g, g))
    # h = ud x c, with c's components as scalars (no broadcast copy of c)
    c0, c1, c2 = c[0], c[1], c[2]
    u0, u1, u2 = ud[:, 0], ud[:, 1], ud[:, 2]
    h = np.empty_like(ud)
    h[:, 0] = u1 * c2 - u2 * c1
    h[:, 1] = u2 * c0 - u0 * c2
    h[:, 2] = u0 * c1 - u1 * c0
    dv = ua - ud
    with np.errstate(invalid="ignore", divide="ignore"):
        along = np.einsum("ij,ij->i", dv, g) / sin
        across = np.einsum("ij,ij->i", dv, h) / sin
    return along, across, sin


def epipole_directions(l: np.ndarray) -> np.ndarray:
    """(2, 3) the two epipole directions ``+l`` and ``-l`` (where all bi-conics meet)."""
    l = np.asarray(l, dtype=np.float64) / np.linalg.norm(l)
    return np.stack([l, -l])


def epipole_pixels(camera: Camera, l: np.ndarray) -> np.ndarray:
    """(2, 2) image epipoles of the common line l: pixels of the mirror points along +l and -l
    (no rim test: an epipole can lie outside the visible ring, e.g. straight down)."""
    return camera.pixel_from_direction(epipole_directions(l))


def biconic_polyline(camera: Camera, xd, xa, samples: int = 181) -> np.ndarray:
    """Image bi-conic of one pair, for drawing: (samples, 2) pixels of the plane
    ``psi: n = xd x xa`` cut with the mirror, NaN where the conic leaves the mirror's rim.

    xd, xa: (3,) mirror points (or directions) of the pair in the overlaid mirror frame.
    """
    xd = np.asarray(xd, dtype=np.float64).reshape(3)
    xa = np.asarray(xa, dtype=np.float64).reshape(3)
    n = np.cross(xd, xa)
    nn = np.linalg.norm(n)
    if nn == 0:
        raise InputError("xd/xa", "two distinct directions", "parallel points")
    n /= nn
    u = xd / np.linalg.norm(xd)
    w = np.cross(n, u)
    t = np.linspace(-np.pi, np.pi, samples)
    d = np.cos(t)[:, None] * u + np.sin(t)[:, None] * w
    x = camera.mirror_from_direction(d)
    x[~camera._inside_rim_mirror(x)] = np.nan
    return camera.pixel_from_mirror(x)


@functools.lru_cache(maxsize=8)
def _chord_steps(segments: int) -> np.ndarray:
    """(segments + 1, 1) fractions from 0 to 1 along a chord, read-only."""
    t = np.linspace(0.0, 1.0, segments + 1)[:, None]
    t.flags.writeable = False
    return t


def arc_lengths_px(camera: Camera, ud: np.ndarray, ua: np.ndarray, segments: int = 4) -> np.ndarray:
    """(N,) length in pixels of each pair's image bi-conic between its two points.

    ud, ua: (N, 3) unit directions. The bi-conic of a pair is the image of the great circle
    through ud and ua (the plane psi meets the view sphere in it); the arc between the two is
    sampled at ``segments + 1`` directions along the chord from ud to ua (each seen from the
    focus, so they lie on the arc), each mapped through the mirror to a pixel, and the
    polyline's length summed. Once the views are auto-epipolar the bi-conic *is* the pair's
    epipolar conic, so this is the paper's s_i, "the distance between m_ai and m_di computed
    along the conic C_di". The polyline is never longer than the arc; measured against a fine
    spherical sampling (default camera, 4 segments): the sum over all pairs is 1 % short at
    the paper's 12 m start, 5e-4 at 2 m and 2e-6 at 10 cm from the goal (where it decides when
    to stop); the error falls as 1/segments^2.
    """
    t = _chord_steps(segments)
    # Points of the chord from ud to ua, seen from the focus, sweep the same great-circle arc
    # (pixel_from_direction takes any norm), at a speed that varies by less than 2x for arcs
    # below 90 degrees: no trigonometry needed. Component by component, (K + 1, N) each.
    dv = ua - ud
    x = ud[:, 0] + t * dv[:, 0]
    y = ud[:, 1] + t * dv[:, 1]
    z = ud[:, 2] + t * dv[:, 2]
    u, v = camera._pixel_components(x, y, z)
    du, dw = u[1:] - u[:-1], v[1:] - v[:-1]
    seg = np.ascontiguousarray(np.sqrt(du * du + dw * dw).T)  # (N, K)
    out = np.add.reduce(seg, axis=1)
    # the segments are >= 0 or NaN: all are finite exactly when their total is
    if math.isfinite(np.add.reduce(out)):
        return out
    bad = ~np.isfinite(seg)
    # The arc passes above the mirror's asymptote (no image there) or is a half turn:
    # measure those segments by their angle at the median pixels-per-radian of the rest.
    d = np.stack([x.T, y.T, z.T], axis=2)  # (N, K + 1, 3)
    dn = d / np.linalg.norm(d, axis=2, keepdims=True)
    seg_ang = np.arccos(np.clip(np.einsum("nki,nki->nk", dn[:, 1:], dn[:, :-1]), -1, 1))
    seg_ang = np.where(np.isfinite(seg_ang), seg_ang, np.pi / segments)
    good = ~bad & (seg_ang > 0)
    scale = float(np.median(seg[good] / seg_ang[good])) if good.any() else camera.f_mean
    seg = np.where(bad, seg_ang * scale, seg)
    return np.sum(seg, axis=1)


def azimuths(camera: Camera, m: np.ndarray) -> np.ndarray:
    """(N,) image azimuths, radians: the paper's arctan(m_y / m_x) with the image centred on
    (cx, cy), i.e. the azimuth of the ray seen at each pixel (the camera's own measure: exact
    for a distorted camera too)."""
    return camera.pixel_azimuths(m)


def summed_azimuth_difference(camera: Camera, md: np.ndarray, ma: np.ndarray) -> float:
    """phi = sum_i |wrap(az(ma_i) - az(md_i))|, radians (paper Sec. IV, Fig. 6b).

    The paper sums the signed differences; features on the two sides of the baseline then
    cancel, so episervo sums their magnitudes, which fall monotonically to zero as the robot
    moves to the goal along the baseline.
    """
    d = azimuths(camera, ma) - azimuths(camera, md)
    return float(np.sum(np.abs(wrap_angle(d))))


def heading_from_azimuths(ud: np.ndarray, ua: np.ndarray) -> float:
    """Heading error theta_actual - theta_desired, radians in (-pi, pi], as the circular
    median of the features' azimuth changes. ud, ua: (N, 3) desired and current directions
    (or mirror points) in the mirror frame. Coarse (the parallax of a translation spreads
    the changes, about symmetrically) but unambiguous, and the azimuths depend on the image
    centre and aspect only, not on the mirror's shape or the focal length."""
    d = wrap_angle(np.arctan2(ud[:, 1], ud[:, 0]) - np.arctan2(ua[:, 1], ua[:, 0]))
    mean = math.atan2(float(np.sin(d).sum()), float(np.cos(d).sum()))
    return float(wrap_angle(mean + float(np.median(wrap_angle(d - mean)))))
