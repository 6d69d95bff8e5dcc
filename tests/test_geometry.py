"""Epipolar geometry and bi-conics: properties on random scenes and motions."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from episervo.biconic import (
    heading_from_azimuths,
    arc_lengths_px,
    auto_epipolar,
    biconic_polyline,
    epipole_pixels,
    heading_from_rotation_scan,
    unit,
    xi_under_rotation,
)
from episervo.epipolar import epipoles, essential_from_motion, estimate_essential
from episervo.errors import InputError
from episervo.frames import integrate_body_twist, relative_motion, rot_z, wrap_angle

from conftest import random_scene_points

planar = st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-np.pi, np.pi))


def views(camera, seed, qd, qa, n=150):
    """Mirror points of the same scene seen from two planar poses (desired, actual)."""
    rng = np.random.default_rng(seed)
    P = random_scene_points(rng, n, camera)  # in the desired mirror frame
    R, t = relative_motion(qd, qa)
    Pa = (P - t) @ R  # X_a = R^T (X_d - t)
    xd, xa = camera.to_mirror(P), camera.to_mirror(Pa)
    ok = np.isfinite(xd[:, 0]) & np.isfinite(xa[:, 0])
    return xd[ok], xa[ok], R, t


@settings(max_examples=40, deadline=None)
@given(qa=planar, seed=st.integers(0, 2**31))
def test_essential_annihilates_true_correspondences(camera, qa, seed):
    xd, xa, R, t = views(camera, seed, (0, 0, 0), qa)
    E = essential_from_motion(R, t)
    r = np.einsum("ij,jk,ik->i", unit(xd), E, unit(xa))
    assert np.max(np.abs(r)) < 1e-12 * max(1.0, np.linalg.norm(t))
    cd, ca = epipoles(E)
    if np.linalg.norm(t) > 1e-6:
        assert abs(abs(cd @ t) / np.linalg.norm(t) - 1) < 1e-9  # c_d along the baseline
        assert abs(abs(ca @ (R.T @ t)) / np.linalg.norm(t) - 1) < 1e-9


@settings(max_examples=25, deadline=None)
@given(qa=planar, seed=st.integers(0, 2**31))
def test_eight_point_recovers_essential(camera, qa, seed):
    assume(np.hypot(qa[0], qa[1]) >= 0.1)
    xd, xa, R, t = views(camera, seed, (0, 0, 0), qa)
    E = essential_from_motion(R, t)
    E /= np.linalg.norm(E)
    for planar_model in (False, True):
        Eh = estimate_essential(xd, xa, planar=planar_model)
        assert min(np.linalg.norm(Eh - E), np.linalg.norm(Eh + E)) < 1e-6


def test_eight_point_needs_enough_pairs(camera):
    with pytest.raises(InputError, match=">= 8"):
        estimate_essential(np.ones((5, 3)), np.ones((5, 3)))


@settings(max_examples=40, deadline=None)
@given(x=st.floats(-10, 10), y=st.floats(-10, 10), seed=st.integers(0, 2**31))
def test_xi_zero_for_pure_translation_and_l_along_t(camera, x, y, seed):
    assume(np.hypot(x, y) >= 0.05)
    xd, xa, R, t = views(camera, seed, (0, 0, 0), (x, y, 0.0))
    for on in ("unit", "mirror"):
        r = auto_epipolar(xd, xa, on=on)
        assert r.xi <= 1e-25 * max(1.0, r.sigma[0] ** 2)
        assert abs(abs(r.l @ t) / np.linalg.norm(t) - 1) < 1e-9


@settings(max_examples=40, deadline=None)
@given(qa=planar, seed=st.integers(0, 2**31))
def test_xi_clearly_positive_with_rotation(camera, qa, seed):
    # With no translation at all, a half turn is degenerate too: every normal xd x Rz(pi) xd is
    # horizontal, M has rank 2 and xi = 0 (any vertical plane contains the "baseline").
    assume(abs(qa[2]) >= np.radians(1) and np.hypot(qa[0], qa[1]) >= 0.1)
    xd, xa, _, _ = views(camera, seed, (0, 0, 0), qa)
    assert auto_epipolar(xd, xa).xi > 1e-6


def test_xi_grows_with_heading_error_near_zero(camera):
    xi = [
        auto_epipolar(*views(camera, 5, (0, 0, 0), (6, -3, np.radians(h)))[:2]).xi
        for h in (0.01, 0.1, 1, 10)
    ]
    assert all(a < b for a, b in zip(xi, xi[1:]))


def test_rotation_scan_matches_direct_measure_and_finds_heading(camera):
    xd, xa, _, _ = views(camera, 9, (0, 0, 0), (7, 4, np.radians(130)))
    ud, ua = unit(xd), unit(xa)
    psi = np.linspace(-3, 3, 13)
    direct = [auto_epipolar(ud, ua @ rot_z(p).T).xi for p in psi]
    np.testing.assert_allclose(xi_under_rotation(ud, ua, psi), direct, rtol=1e-6, atol=1e-12)
    assert abs(heading_from_rotation_scan(ud, ua) - np.radians(130)) < 1e-3


@settings(max_examples=60, deadline=None)
@given(qa=planar, seed=st.integers(0, 2**31))
def test_the_azimuths_put_the_heading_in_its_half_circle(camera, qa, seed):
    """The features' azimuth changes give the heading to within a few tens of degrees at any
    pose of the hall (never near half a turn off), and the xi scan kept to the half circle
    about it finds the heading itself (ALIGN: xi's minimum near the half turn cannot win)."""
    xd, xa, _, _ = views(camera, seed, (0, 0, 0), qa)
    ud, ua = unit(xd), unit(xa)
    coarse = heading_from_azimuths(ud, ua)
    assert abs(wrap_angle(coarse - qa[2])) < np.radians(45)
    fine = heading_from_rotation_scan(ud, ua, near=coarse)
    assert abs(wrap_angle(fine - qa[2])) < np.radians(0.1)
    # the scan kept away from the truth cannot find it
    away = heading_from_rotation_scan(ud, ua, near=wrap_angle(qa[2] + np.pi), spread=1.0)
    assert abs(wrap_angle(away - qa[2])) > 1.0


def test_epipoles_lie_on_every_biconic_in_auto_epipolar_configuration(camera):
    xd, xa, _, t = views(camera, 2, (0, 0, 0), (3, -2, 0.0))
    r = auto_epipolar(xd, xa)
    ud, ua = unit(xd), unit(xa)
    n = unit(np.cross(ud, ua))
    # both epipole directions are in every bi-conic plane (Proposition 1)
    assert np.max(np.abs(n @ r.l)) < 1e-12
    e = epipole_pixels(camera, r.l)
    assert e.shape == (2, 2) and np.all(np.isfinite(e))
    pl = biconic_polyline(camera, xd[0], xa[0])
    assert pl.shape[1] == 2 and np.isfinite(pl).sum() > 20


def test_arc_length_along_biconic(camera):
    xd, xa, _, _ = views(camera, 4, (0, 0, 0), (2, 1, 0.0))
    ud, ua = unit(xd), unit(xa)
    coarse = arc_lengths_px(camera, ud, ua, segments=1)  # the straight chord
    fine = arc_lengths_px(camera, ud, ua, segments=8)
    exact = arc_lengths_px(camera, ud, ua, segments=256)
    assert np.all(fine >= coarse - 1e-9)  # a curve is never shorter
    np.testing.assert_allclose(fine, exact, rtol=2e-3)
    np.testing.assert_allclose(arc_lengths_px(camera, ud, ud), 0.0, atol=1e-9)


def test_frames_helpers():
    assert wrap_angle(3 * np.pi) == pytest.approx(np.pi)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)
    p = (1.0, 2.0, 0.3)
    # a full circle of constant twist returns to the start
    q = p
    for _ in range(100):
        q = integrate_body_twist(q, 0.5, 0.0, 2 * np.pi / 10.0, 0.1)
    np.testing.assert_allclose(q, p, atol=1e-9)
    q = integrate_body_twist((0, 0, np.pi / 2), 1.0, 0.0, 0.0, 2.0)
    np.testing.assert_allclose(q, (0, 2, np.pi / 2), atol=1e-12)


def test_ransac_rejects_outliers(camera):
    from episervo.epipolar import ransac_essential

    xd, xa, R, t = views(camera, 12, (0, 0, 0), (6.0, -2.0, 0.7), n=200)
    rng = np.random.default_rng(1)
    bad = rng.choice(len(xa), 40, replace=False)
    xa = xa.copy()
    xa[bad] = xa[rng.permutation(bad)]  # 40 wrong correspondences
    E, inl = ransac_essential(xd, xa, rng=np.random.default_rng(2))
    assert E is not None
    truly_bad = np.zeros(len(xa), bool)
    truly_bad[bad] = True
    assert not np.any(inl & truly_bad)  # no outlier kept
    assert np.count_nonzero(inl) >= 0.95 * (len(xa) - 40)
    Et = essential_from_motion(R, t)
    Et /= np.linalg.norm(Et)
    assert min(np.linalg.norm(E - Et), np.linalg.norm(E + Et)) < 1e-6


@settings(max_examples=40, deadline=None)
@given(qa=planar, seed=st.integers(0, 2**31))
def test_two_point_planar_solver_recovers_the_motion(camera, qa, seed):
    from episervo.epipolar import _planar_two_point

    xd, xa, R, t = views(camera, seed, (0, 0, 0), qa, n=40)
    assume(len(xd) >= 10 and np.linalg.norm(t) > 1e-3)
    ud = xd / np.linalg.norm(xd, axis=1, keepdims=True)
    ua = xa / np.linalg.norm(xa, axis=1, keepdims=True)
    Et = essential_from_motion(R, t)
    Et /= np.linalg.norm(Et)
    # one of at most two solutions from any two pairs is the true E (up to sign)
    Es = _planar_two_point(ud[:2], ua[:2])
    assert 1 <= len(Es) <= 2
    assert min(min(np.linalg.norm(E - Et), np.linalg.norm(E + Et)) for E in Es) < 1e-6


def test_ransac_sample_count_adapts_to_the_inlier_share():
    from episervo.epipolar import ransac_samples_needed

    assert ransac_samples_needed(1.0, 2, 0.999) == 1
    # two-point samples at 20 % inliers: 1 - 0.96^n >= 0.999
    n = ransac_samples_needed(0.2, 2, 0.999)
    assert 1 - 0.96**n >= 0.999 > 1 - 0.96 ** (n - 1)
    assert ransac_samples_needed(0.2, 4, 0.999) > 10 * n
    assert ransac_samples_needed(0.0, 2, 0.999) >= 2000


def test_ransac_finds_a_fifth_of_inliers(camera):
    """A far start: most candidate pairs are wrong; the minimal two-point sample still finds
    the true motion within the default sample budget."""
    from episervo.epipolar import ransac_essential

    xd, xa, R, t = views(camera, 5, (0, 0, 0), (7.0, 4.0, 2.0), n=200)
    rng = np.random.default_rng(3)
    n_bad = int(0.8 * len(xa))
    bad = rng.choice(len(xa), n_bad, replace=False)
    xa = xa.copy()
    xa[bad] = xa[rng.permutation(bad)]
    E, inl = ransac_essential(xd, xa, rng=np.random.default_rng(4))
    assert E is not None
    good = np.ones(len(xa), bool)
    good[bad] = False
    assert np.count_nonzero(inl & good) >= 0.9 * np.count_nonzero(good)
    assert np.count_nonzero(inl & ~good) <= 0.05 * n_bad
