"""The compiled kernels of the rotation solvers (evaluation/rotation/_kernels.py) against their NumPy /
Python references, on the bench's typical 100 Hz pair with and without outliers."""

import cv2
import numpy as np
import pytest

from evaluation.rotation import _kernels as kn
from evaluation.rotation import rotation_angle_rad, solve
from evaluation.rotation.linear import rotation_from_essential, rotation_from_essential_reference
from evaluation.rotation.refine import (
    baseline_from_essential,
    normalised_points,
    refine_rotation_sampson,
    refine_rotation_sampson_reference,
)
from evaluation.rotation.robust import (
    RobustOptions,
    hartley_normalisation,
    mixture_nll,
    sampson_sq_px,
    seven_point_batch,
)
from evaluation.rotation.solvers import EightPointOptions
from vsaa.camera import measure, preset
from vsaa.features import PrismOptions, prism_points, project_along
from vsaa.paths import OwnPathOptions, own_trajectory

CAM = preset("wvga_70")


@pytest.fixture(scope="module")
def pair():
    own = own_trajectory(OwnPathOptions(kind="sinusoidal", duration_s=2.0))
    sc = project_along(prism_points(PrismOptions(n_points=1000, seed=0)), own, CAM, frames=[100, 101])
    vis = np.nonzero(sc.visible[0] & sc.visible[1])[0][:350]
    uv1 = measure(sc.uv[0][vis], "rounded")
    uv2 = measure(sc.uv[1][vis], "rounded")
    return uv1, uv2, sc.R_cam_from_world[1] @ sc.R_cam_from_world[0].T


def with_outliers(uv, fraction=0.3, seed=0):
    rng = np.random.default_rng(seed)
    out = uv.copy()
    bad = rng.random(len(out)) < fraction
    out[bad] = rng.uniform([0, 0], [CAM.width_px - 1, CAM.height_px - 1], (bad.sum(), 2))
    return out


def test_lm_kernel_matches_numpy_reference(pair):
    uv1, uv2, _ = pair
    K = CAM.K
    Kinv = np.linalg.inv(K)
    x1, x2 = normalised_points(uv1, Kinv), normalised_points(uv2, Kinv)
    np.testing.assert_allclose(kn.normalised_pair(uv1, uv2, K), np.stack([x1, x2]), rtol=0, atol=1e-15)
    E = cv2.findEssentialMat(uv1, uv2, K, cv2.RANSAC, 0.999, 1.0)[0][:3]
    R0, _ = rotation_from_essential(E)
    t0 = baseline_from_essential(E, R0)
    for iterations in (1, 3, 10):
        Ra, ta, ia = refine_rotation_sampson(R0, t0, x1, x2, max_iterations=iterations)
        Rb, tb, ib = refine_rotation_sampson_reference(R0, t0, x1, x2, max_iterations=iterations)
        assert ia["iterations"] == ib["iterations"]
        assert ia["cost"] == pytest.approx(ib["cost"], rel=1e-9)
        assert ia["cost"] <= ia["cost0"]
        assert rotation_angle_rad(Ra @ Rb.T) < 1e-10
        assert abs(abs(float(ta @ tb)) - 1.0) < 1e-10


def test_robust_scores_match_numpy_reference(pair):
    uv1, uv2, _ = pair
    bad = with_outliers(uv2)
    n = len(uv1)
    T1, p = hartley_normalisation(uv1)
    T2, q = hartley_normalisation(bad)
    idx = np.argpartition(np.random.default_rng(1).random((40, n)), 7, axis=1)[:, :7]
    Fn, valid = seven_point_batch(p[idx], q[idx])
    F = T2.T @ Fn[valid] @ T1
    x1h, x2h = np.column_stack([uv1, np.ones(n)]), np.column_stack([bad, np.ones(n)])
    e2 = sampson_sq_px(F, x1h, x2h)
    # the epipolar numerator cancels near 0: absolute agreement there (px^2), relative elsewhere
    np.testing.assert_allclose(kn.sampson_sq(F, uv1, bad), e2, rtol=1e-9, atol=1e-6)
    v = 900.0
    nll, gamma = mixture_nll(e2, 0.41, v)
    s, g = kn.robust_scores(F, uv1, bad, 0.41, v, True, 10, 1e-4)
    assert int(np.argmin(s)) == int(np.argmin(nll))
    best = np.argsort(nll)[:10]  # the hypotheses that matter: each converges on its own, to em_tol
    np.testing.assert_allclose(s[best], nll[best], rtol=1e-4)
    np.testing.assert_allclose(g[best], gamma[best], atol=1e-3)
    t2 = 3.841458820694124 * 0.41 ** 2
    s, g = kn.robust_scores(F, uv1, bad, 0.41, v, False, 10, 1e-4)
    np.testing.assert_allclose(s, np.minimum(e2, t2).sum(axis=1), rtol=1e-9)
    np.testing.assert_allclose(g, (e2 < t2).mean(axis=1))


def test_seven_point_kernel_solutions_are_exact(pair):
    uv1, uv2, _ = pair
    bad = with_outliers(uv2)
    n = len(uv1)
    _, p = hartley_normalisation(uv1)
    _, q = hartley_normalisation(bad)
    idx = np.argpartition(np.random.default_rng(2).random((500, n)), 7, axis=1)[:, :7]
    _, va = seven_point_batch(p[idx], q[idx])
    Fb, vb = kn.seven_point(p, q, idx)
    # the same count of real roots nearly everywhere (a near-double root's tiny imaginary part depends on
    # the basis of the null space, which differs between the two QR implementations)
    assert (va.sum(axis=1) == vb.sum(axis=1)).mean() > 0.97
    ph = np.concatenate([p[idx], np.ones((500, 7, 1))], axis=2)
    qh = np.concatenate([q[idx], np.ones((500, 7, 1))], axis=2)
    for s, r in zip(*np.nonzero(vb)):
        F = Fb[s, r]
        assert np.linalg.norm(F) == pytest.approx(1.0)
        assert np.abs(np.einsum("ij,jk,ik->i", qh[s], F, ph[s])).max() < 1e-9
        assert abs(np.linalg.det(F)) < 1e-9


def test_closed_form_rotation_kernel_matches_python():
    rng = np.random.default_rng(3)
    for _ in range(50):
        w = rng.normal(0, 0.05, 3)
        R = cv2.Rodrigues(w)[0]
        t = rng.normal(size=3)
        E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R * rng.uniform(0.1, 10)
        E = E + rng.normal(0, 1e-4, (3, 3))  # full rank: the SVD fallback
        u, s, vt = np.linalg.svd(E)
        for M in (E, (u * [s[0], s[1], 0.0]) @ vt):
            Ra, aa = rotation_from_essential(M)
            Rb, ab = rotation_from_essential_reference(M)
            np.testing.assert_allclose(Ra, Rb, atol=1e-12)
            np.testing.assert_allclose(aa, ab, atol=1e-9)
    assert rotation_from_essential(np.zeros((3, 3)))[0] is None


def test_eight_point_qr_kernel_agrees_with_svd_and_reports_non_finite(pair):
    uv1, uv2, _ = pair
    a = solve("eight_point", uv1, uv2, CAM.K)
    b = solve("eight_point", uv1, uv2, CAM.K, EightPointOptions(method="svd"))
    assert a.ok and b.ok
    assert rotation_angle_rad(a.R_cam2_from_cam1 @ b.R_cam2_from_cam1.T) < 1e-12
    assert a.diagnostics["conditioning"] == pytest.approx(b.diagnostics["conditioning"], rel=1e-9)
    At, _, finite = kn.design8(uv1, uv2, True)
    assert finite and At.shape == (9, len(uv1)) and At.T.flags.f_contiguous
    bad = uv1.copy()
    bad[3, 1] = np.nan
    assert not kn.design8(bad, uv2, True)[2]
    with pytest.raises(ValueError, match="uv1"):
        solve("eight_point", bad, uv2, CAM.K)
    # eight points exactly: the QR needs nine rows; a clear failure, not a crash
    r = solve("eight_point", uv1[:8], uv2[:8], CAM.K)
    assert not r.ok and "conditioning" in r.reason


def test_mlesac_unchanged_on_clean_and_outlier_pairs(pair):
    """The compiled MLESAC finds the rotation to well under a pixel (CPAR) with and without outliers."""
    uv1, uv2, R_true = pair
    for b in (uv2, with_outliers(uv2)):
        r = solve("mlesac", uv1, b, CAM.K, RobustOptions(sigma_px=0.41))
        assert r.ok
        err_px = np.degrees(rotation_angle_rad(r.R_cam2_from_cam1 @ R_true.T)) / CAM.cpar_deg_per_px
        assert err_px < 0.5


def _exact_pairs():
    own = own_trajectory(OwnPathOptions(kind="sinusoidal", duration_s=3.0))
    sc = project_along(prism_points(), own, CAM)
    for i, step in [(0, 1), (120, 5), (250, 20)]:
        v = sc.visible[i] & sc.visible[i + step]
        yield sc.uv[i][v], sc.uv[i + step][v]


def _angle_deg(A, B):
    return float(np.degrees(rotation_angle_rad(A @ B.T)))


def test_householder_r_factor_matches_lapack(pair):
    from scipy.linalg import lapack

    uv1, uv2, _ = pair
    At, _, _ = kn.design8(uv1, uv2, True)
    R_lapack = np.triu(lapack.dgeqrf(At.T)[0][:9])
    R_ours = kn.householder_r9(At)
    assert np.allclose(np.tril(R_ours, -1), 0.0)
    np.testing.assert_allclose(np.abs(R_ours), np.abs(R_lapack), rtol=0, atol=1e-12 * np.abs(R_lapack).max())
    # a rank-deficient system (a repeated column) keeps a zero pivot instead of producing NaN
    At2 = At.copy()
    At2[4] = 0.0
    assert np.isfinite(kn.householder_r9(At2)).all()


def test_hartley_pair_matches_numpy(pair):
    uv1, uv2, _ = pair
    T1, T2, p, q, diag = kn.hartley_pair(uv1, uv2)
    for T, x, uv in ((T1, p, uv1), (T2, q, uv2)):
        Tr, xr = hartley_normalisation(uv)
        np.testing.assert_allclose(T, Tr, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(x, xr, rtol=0, atol=1e-12)
    assert diag == pytest.approx(float(np.hypot(*np.ptp(np.vstack([uv1, uv2]), axis=0))), rel=1e-15)


@pytest.mark.parametrize("case", ["clean", "outliers", "outliers_one_start", "exact"])
def test_fused_refinement_matches_reference(pair, case):
    """The one-call refinement (kernel) and its step-by-step composition give the same pose, inliers and
    start on noisy, outlier and exact pairs, with and without the 8-point second start."""
    from evaluation.rotation.refine import refine_pose, refine_pose_reference

    uv1, uv2, _ = pair
    K = CAM.K
    cases = [(uv1, uv2)] if case in ("clean",) else list(_exact_pairs()) if case == "exact" else [
        (uv1, with_outliers(uv2, seed=s)) for s in range(3)]
    for a, b in cases:
        cv2.setRNGSeed(0)
        E, mask = cv2.findEssentialMat(a, b, K, cv2.RANSAC, 0.999, 1.0)
        R0, _ = rotation_from_essential(E[:3])
        m = mask.ravel().astype(bool)
        inl = None if m.all() else m
        two = case != "outliers_one_start"
        Ra, ia, fa = refine_pose(R0, E[:3], a, b, K, inl, 1.0, eight_point_start=two)
        Rb, ib, fb = refine_pose_reference(R0, E[:3], a, b, K, inl, 1.0, eight_point_start=two)
        assert _angle_deg(Ra, Rb) < 1e-9
        assert np.array_equal(ia, ib)
        assert (fa["start"], fa["iterations"], fa["reselected"]) == (fb["start"], fb["iterations"], fb["reselected"])
        assert fa["cost"] == pytest.approx(fb["cost"], rel=1e-6, abs=1e-24)
        if case == "exact":
            assert fa["start"] == "eight_point" and fa["cost"] < 1e-24


def test_five_point_fused_path_matches_python_path(pair, monkeypatch):
    """Status 3 of the fused five-point kernel hands over to the Python path (which has the SVD
    fallback); both give the same result."""
    uv1, uv2, R_true = pair
    K = CAM.K
    b = with_outliers(uv2)
    fast = [solve("five_point", uv1, x, K) for x in (uv2, b)]
    orig = kn.five_point_post

    def python_path(*args):
        return (*orig(*args)[:-1], 3)

    monkeypatch.setattr(kn, "five_point_post", python_path)
    slow = [solve("five_point", uv1, x, K) for x in (uv2, b)]
    for f, s in zip(fast, slow, strict=True):
        assert f.ok and s.ok
        assert _angle_deg(f.R_cam2_from_cam1, s.R_cam2_from_cam1) < 1e-9
        assert f.n_inliers == s.n_inliers
        assert dict(f.diagnostics).keys() == dict(s.diagnostics).keys()
        assert f.diagnostics["candidate_angles_deg"] == pytest.approx(s.diagnostics["candidate_angles_deg"])
    assert _angle_deg(fast[0].R_cam2_from_cam1, R_true) < 0.05


@pytest.mark.parametrize("scoring", ["mlesac", "msac"])
def test_fused_robust_fundamental_matches_reference(pair, scoring):
    """Same random keys, so the same samples, hypotheses, best model and refits as the step-by-step path."""
    from evaluation.rotation.robust import robust_fundamental, robust_fundamental_reference

    uv1, uv2, _ = pair
    for b in (uv2, with_outliers(uv2, seed=1)):
        o = RobustOptions(scoring=scoring, sigma_px=0.41)
        fa, fb = robust_fundamental(uv1, b, o), robust_fundamental_reference(uv1, b, o)
        assert min(np.abs(fa.F - fb.F).max(), np.abs(fa.F + fb.F).max()) < 1e-10
        assert np.array_equal(fa.inliers, fb.inliers)
        assert (fa.n_samples, fa.n_hypotheses) == (fb.n_samples, fb.n_hypotheses)
        assert sorted(fa.best_sample.tolist()) == sorted(fb.best_sample.tolist())
        assert fa.score == pytest.approx(fb.score, rel=1e-9)
        assert fa.conditioning == pytest.approx(fb.conditioning, rel=1e-8)
