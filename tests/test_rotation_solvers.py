"""Rotation solvers (thesis 2, SPEC §7.4): accuracy on exact data, robustness, failures, frames."""

import cv2
import numpy as np
import pycolmap
import pytest

from evaluation.rotation import (
    SOLVER_NAMES,
    body_from_cam_relative,
    euler_errors_deg,
    rotation_angle_rad,
    solve,
)
from evaluation.rotation.geometry import closest_to_identity, essential_rotation_candidates, skew
from evaluation.rotation.robust import RobustOptions, robust_fundamental, sampson_sq_px, seven_point_batch
from evaluation.rotation.solvers import (
    FivePointOptions,
    _pycolmap_camera,
    recover_pose_rotation,
    rotation_from_essential,
)
from vsaa.camera import measure, preset
from vsaa.conventions import BODY_FROM_CAM_FORWARD, rot_x, rot_y, rot_z, world_from_body_rotation
from vsaa.features import prism_points, project_along
from vsaa.paths import CameraMount, OwnPathOptions, own_trajectory

CAM = preset("wvga_70")
CPAR = CAM.cpar_deg_per_px
RBC = CameraMount().body_from_cam.R


@pytest.fixture(scope="module")
def scene():
    """A 3 s sinusoidal path (100 Hz) over the booklet's 350-point prism."""
    own = own_trajectory(OwnPathOptions(kind="sinusoidal", duration_s=3.0))
    return own, project_along(prism_points(), own, CAM)


def pair(scene, i, step, condition="exact", seed=0):
    own, sc = scene
    j = i + step
    vis = sc.visible[i] & sc.visible[j]
    uv1 = measure(sc.uv[i][vis], condition, seed=seed)
    uv2 = measure(sc.uv[j][vis], condition, seed=seed + 1)
    R_true = sc.R_cam_from_world[j] @ sc.R_cam_from_world[i].T
    return uv1, uv2, R_true, own.R_world_from_body[i], own.R_world_from_body[j]


def max_axis_error_deg(res, Rw1, Rw2):
    assert res.ok, res.reason
    e = euler_errors_deg(body_from_cam_relative(res.R_cam2_from_cam1, RBC), Rw1, Rw2)
    return float(np.max(np.abs(e)))


PAIRS = [(0, 1), (60, 1), (120, 5), (200, 2), (250, 20)]


@pytest.mark.parametrize("i,step", PAIRS)
def test_exact_data_accuracy(scene, i, step):
    uv1, uv2, _, Rw1, Rw2 = pair(scene, i, step)
    five = solve("five_point", uv1, uv2, CAM.K)  # default: OpenCV's RANSAC + our Sampson refinement
    # exact points: the linear 8-point on the inliers fits every point, which no refinement can beat
    assert five.diagnostics["backend"] == "opencv" and five.diagnostics["refine_start"] == "eight_point"
    assert max_axis_error_deg(five, Rw1, Rw2) <= 1e-8
    colmap = solve("five_point", uv1, uv2, CAM.K, FivePointOptions(backend="pycolmap"))  # kept as an option
    assert colmap.diagnostics["backend"] == "pycolmap"
    assert max_axis_error_deg(colmap, Rw1, Rw2) <= 1e-8
    for name in ("eight_point", "mlesac", "msac"):
        assert max_axis_error_deg(solve(name, uv1, uv2, CAM.K), Rw1, Rw2) < 0.01 * CPAR, name
    assert max_axis_error_deg(solve("homography_decomp", uv1, uv2, CAM.K), Rw1, Rw2) < 0.1 * CPAR
    if step == 1:
        # The infinite homography ignores translation: error ~ |t| / (2 * altitude) rad, below a pixel.
        err = max_axis_error_deg(solve("homography", uv1, uv2, CAM.K), Rw1, Rw2)
        assert 1e-3 * CPAR < err < CPAR


def test_homography_error_grows_with_translation(scene):
    errs = [max_axis_error_deg(solve("homography", *pair(scene, 50, s)[:2], CAM.K), *pair(scene, 50, s)[3:])
            for s in (1, 5, 20)]
    assert errs[0] < errs[1] < errs[2]
    assert errs[2] > 5 * errs[0]


def test_opencv_ransac_five_point_is_not_precise_on_exact_data(scene):
    """Why the default refines: OpenCV's RANSAC returns an unrefined minimal-sample E."""
    errs = []
    for i, step in PAIRS:
        uv1, uv2, _, Rw1, Rw2 = pair(scene, i, step)
        r = solve("five_point", uv1, uv2, CAM.K, FivePointOptions(backend="opencv", refine=False))
        assert "refine_iterations" not in r.diagnostics
        errs.append(max_axis_error_deg(r, Rw1, Rw2))
    assert max(errs) > 1e-6  # orders of magnitude above the refined result (<= 1e-8)


def test_closest_to_identity_where_recover_pose_fails(scene):
    """At 100 Hz (0.25 m baseline, 300-3000 m depth) cheirality cannot pick the rotation."""
    wrong_cv, wrong_ours = 0, 0
    for i in range(0, 250, 25):
        uv1, uv2, R_true, _, _ = pair(scene, i, 1, "rounded", seed=i)
        E, _ = cv2.findEssentialMat(uv1, uv2, CAM.K, cv2.RANSAC, 0.999, 1.0)
        R_cv, _ = recover_pose_rotation(uv1, uv2, CAM.K, E[:3])
        R_ours, angles = rotation_from_essential(E[:3])
        wrong_cv += np.degrees(rotation_angle_rad(R_cv @ R_true.T)) > 90
        wrong_ours += np.degrees(rotation_angle_rad(R_ours @ R_true.T)) > 90
        assert min(angles) < 2 and max(angles) > 178
    assert wrong_ours == 0
    assert wrong_cv >= 2  # recoverPose picks the twisted-pair rotation (a half turn off)


def test_essential_candidates_and_choice():
    R = rot_x(0.01) @ rot_y(-0.02) @ rot_z(0.003)
    t = np.array([0.1, -0.05, 1.0])
    Rs, tdir = essential_rotation_candidates(skew(t) @ R)
    assert min(rotation_angle_rad(Rc @ R.T) for Rc in Rs) < 1e-12
    assert np.isclose(abs(tdir @ t) / np.linalg.norm(t), 1.0)
    assert rotation_angle_rad(Rs[closest_to_identity(Rs)] @ R.T) < 1e-12


def with_outliers(uv2, frac, seed):
    rng = np.random.default_rng(seed)
    out = rng.random(len(uv2)) < frac
    bad = uv2.copy()
    bad[out] = rng.uniform([0, 0], [CAM.width_px - 1, CAM.height_px - 1], (out.sum(), 2))
    return bad, out


def reference_rotations(uv1, uv2, threshold_px):
    """pycolmap LO-RANSAC F and E, OpenCV USAC_ACCURATE F: rotations closest to identity."""
    K = CAM.K
    refs = {}
    o = pycolmap.estimate_fundamental_matrix(uv1, uv2, pycolmap.RANSACOptions(max_error=threshold_px, random_seed=0))
    refs["pycolmap_F"] = rotation_from_essential(K.T @ o["F"] @ K)[0]
    camc = _pycolmap_camera(K, np.vstack([uv1, uv2]))
    o = pycolmap.estimate_essential_matrix(uv1, uv2, camc, camc,
                                           pycolmap.RANSACOptions(max_error=threshold_px, random_seed=0))
    refs["pycolmap_E"] = rotation_from_essential(o["E"])[0]
    F, _ = cv2.findFundamentalMat(uv1, uv2, cv2.USAC_ACCURATE, threshold_px, 0.999)
    refs["opencv_usac_F"] = rotation_from_essential(K.T @ F[:3] @ K)[0]
    return refs


@pytest.mark.parametrize("i,step", [(50, 1), (200, 20)])
def test_mlesac_with_30_percent_outliers(scene, i, step):
    uv1, uv2, _R_true, Rw1, Rw2 = pair(scene, i, step)
    bad, out = with_outliers(uv2, 0.3, seed=i)
    assert 0.2 < out.mean() < 0.4
    assert max_axis_error_deg(solve("eight_point", uv1, bad, CAM.K), Rw1, Rw2) > 10 * CPAR  # plain 8-point fails
    opts = RobustOptions(sigma_px=0.05)
    ml = solve("mlesac", uv1, bad, CAM.K, opts)
    ms = solve("msac", uv1, bad, CAM.K, opts)
    # Recovered to below a pixel. Not to 0.01 px: at 100 Hz parallax a contaminated 7-point sample can
    # still fit every inlier (F is nearly degenerate), and pycolmap's / OpenCV's F estimators show the
    # same slack (see the bench's agreement figures).
    assert max_axis_error_deg(ml, Rw1, Rw2) < CPAR
    assert max_axis_error_deg(ms, Rw1, Rw2) < CPAR
    mask = np.asarray(ml.diagnostics["inlier_mask"])
    # The mask is the refined model's: an outlier that happens to lie within 0.1 px of its epipolar line
    # pulls the least-squares refinement a little, and may push one true inlier out of 1.96 sigma.
    assert (~mask & ~out).sum() <= 2 and (mask & out).sum() <= 5
    assert 0.6 < ml.diagnostics["gamma"] < 0.8


@pytest.mark.parametrize("i,step", [(50, 1), (200, 20)])
def test_mlesac_agrees_with_pycolmap_and_opencv(scene, i, step):
    uv1, uv2, *_ = pair(scene, i, step)
    ml = solve("mlesac", uv1, uv2, CAM.K, RobustOptions(sigma_px=0.05))
    for name, Rr in reference_rotations(uv1, uv2, 0.1).items():
        assert np.degrees(rotation_angle_rad(ml.R_cam2_from_cam1 @ Rr.T)) < 0.1 * CPAR, name


def test_mlesac_and_msac_see_the_same_samples(scene):
    uv1, uv2, *_ = pair(scene, 30, 2, "rounded")
    bad, _ = with_outliers(uv2, 0.3, seed=3)
    o = {"sigma_px": 0.4, "min_samples": 64, "max_samples": 64, "seed": 11}
    a = robust_fundamental(uv1, bad, RobustOptions(scoring="mlesac", **o))
    b = robust_fundamental(uv1, bad, RobustOptions(scoring="msac", **o))
    assert a.n_samples == b.n_samples == 64 and a.n_hypotheses == b.n_hypotheses
    c = robust_fundamental(uv1, bad, RobustOptions(scoring="mlesac", **o))
    assert np.array_equal(a.F, c.F)  # seeded: reproducible
    # Both keep (nearly) the same inliers.
    assert (a.inliers != b.inliers).mean() < 0.05


def test_seven_point_exact():
    rng = np.random.default_rng(2)
    X = np.column_stack([rng.uniform(-5, 5, (7, 2)), rng.uniform(8, 20, 7)])
    R, t = rot_y(0.05) @ rot_x(0.02), np.array([0.3, 0.1, 0.2])
    x1 = X[:, :2] / X[:, 2:]
    X2 = X @ R.T + t
    x2 = X2[:, :2] / X2[:, 2:]
    F, valid = seven_point_batch(x1[None], x2[None])
    assert valid.any()
    E = skew(t) @ R
    E = E / np.linalg.norm(E)
    d = [min(np.linalg.norm(f - E), np.linalg.norm(f + E)) for f in F[0][valid[0]]]
    assert min(d) < 1e-8
    e2 = sampson_sq_px(F[0][valid[0]], np.column_stack([x1, np.ones(7)]), np.column_stack([x2, np.ones(7)]))
    assert e2.max() < 1e-20


@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_too_few_points_and_degenerate(name):
    uv = np.array([[10.0, 20.0], [30.0, 40.0], [50.0, 70.0]])
    r = solve(name, uv, uv + 1.0, CAM.K)
    assert not r.ok and "too few points" in r.reason and r.n_inliers == 0
    assert np.all(np.isnan(r.R_cam2_from_cam1))
    # All points on one line: no homography, no F.
    line = np.column_stack([np.linspace(0, 700, 40), np.linspace(10, 400, 40)])
    r = solve(name, line, line + [0.5, 0.2], CAM.K)
    if name != "five_point":  # pycolmap may still return a model on a line; ours must refuse
        assert not r.ok and r.reason, (name, r)


def test_bad_arguments_raise():
    uv = np.zeros((10, 2))
    with pytest.raises(ValueError, match="uv1"):
        solve("eight_point", np.zeros((10, 3)), uv, CAM.K)
    with pytest.raises(ValueError, match="uv2"):
        solve("eight_point", uv, np.zeros((9, 2)), CAM.K)
    with pytest.raises(ValueError, match="K"):
        solve("eight_point", uv, uv, np.eye(4))
    with pytest.raises(ValueError, match="solver"):
        solve("seven_point", uv, uv, CAM.K)
    with pytest.raises(ValueError, match="non-finite"):
        solve("homography", np.full((10, 2), np.nan), uv, CAM.K)
    with pytest.raises(ValueError, match="backend"):
        FivePointOptions(backend="poselib")
    with pytest.raises(ValueError, match="options"):
        solve("mlesac", uv, uv, CAM.K, FivePointOptions())


def test_body_frame_conversion_and_euler_errors():
    # A camera rotation about its optical axis (cam z) is a body roll (body x).
    Rc = rot_z(0.01)
    Rb = body_from_cam_relative(Rc, BODY_FROM_CAM_FORWARD)
    assert np.allclose(Rb, rot_x(0.01), atol=1e-15)
    Rw1 = world_from_body_rotation(0.3, 0.05, 1.0)
    Rw2 = world_from_body_rotation(0.31, 0.04, 1.02)
    R21 = Rw2.T @ Rw1  # body2 from body1
    for mode in ("relative", "attitude"):
        assert np.abs(euler_errors_deg(R21, Rw1, Rw2, mode=mode)).max() < 1e-12
    # A small extra roll shows up on the roll axis only.
    e = euler_errors_deg(rot_x(-np.radians(0.1)) @ R21, Rw1, Rw2, mode="attitude")
    assert abs(abs(e[0]) - 0.1) < 1e-9 and np.abs(e[1:]).max() < 1e-9


def test_pure_translation_pair_on_a_straight_leg():
    """Zero rotation (zigzag straight leg): the case where a short LO-RANSAC picked a 0.13 deg model."""
    own = own_trajectory(OwnPathOptions(kind="zigzag"))
    sc = project_along(prism_points(), own, CAM, frames=[3120, 3121])
    assert np.allclose(own.body_rates_radps[3120], 0.0)
    v = sc.visible[0] & sc.visible[1]
    R_true = sc.R_cam_from_world[1] @ sc.R_cam_from_world[0].T
    for name in ("five_point", "eight_point", "mlesac"):
        r = solve(name, sc.uv[0][v], sc.uv[1][v], CAM.K)
        assert np.degrees(rotation_angle_rad(r.R_cam2_from_cam1 @ R_true.T)) <= 1e-8, name


def test_sampson_refinement_reduces_cost(scene):
    from evaluation.rotation.refine import refine_rotation_sampson
    uv1, uv2, R_true, _, _ = pair(scene, 100, 20)
    Kinv = np.linalg.inv(CAM.K)
    x1 = Kinv @ np.vstack([uv1.T, np.ones(len(uv1))])
    x2 = Kinv @ np.vstack([uv2.T, np.ones(len(uv2))])
    t0 = np.array([0.0, 0.1, 1.0])  # roughly along the optical axis (forward flight), not the true t
    R0 = rot_x(np.radians(0.05)) @ R_true
    R, t, info = refine_rotation_sampson(R0, t0, x1, x2, max_iterations=20)
    assert info["cost"] < 1e-3 * info["cost0"]
    assert rotation_angle_rad(R @ R_true.T) < 0.2 * rotation_angle_rad(R0 @ R_true.T)
    assert np.isclose(np.linalg.norm(t), 1.0)
    r = solve("five_point", uv1, uv2, CAM.K, FivePointOptions(backend="opencv", refine=True))
    assert r.ok and r.diagnostics["refine_cost"] <= r.diagnostics["refine_cost0"]


def test_mlesac_sampson_refinement_helps_on_rounded_points_with_outliers(scene):
    plain, refined = [], []
    for i in (20, 80, 140, 200, 260):
        uv1, uv2, R_true, _, _ = pair(scene, i, 1, "rounded")
        bad, _ = with_outliers(uv2, 0.3, seed=i)
        for opts, acc in ((RobustOptions(sigma_px=0.41, sampson_refine=False), plain),
                          (RobustOptions(sigma_px=0.41), refined)):  # the refinement is on by default
            r = solve("mlesac", uv1, bad, CAM.K, opts)
            acc.append(np.degrees(rotation_angle_rad(r.R_cam2_from_cam1 @ R_true.T)) / CPAR)
    assert np.median(refined) < np.median(plain)
    assert np.median(refined) < 1.0


def test_eight_point_opencv_backend_agrees_with_ours():
    import numpy as np

    from evaluation.rotation.solvers import EightPointOptions, solve
    from vsaa.camera import preset
    from vsaa.features import PrismOptions, prism_points, project_along
    from vsaa.paths import OwnPathOptions, own_trajectory
    cam = preset("wvga_70")
    own = own_trajectory(OwnPathOptions(kind="sinusoidal", duration_s=2))
    sc = project_along(prism_points(PrismOptions()), own, cam, frames=[0, 20])
    vis = sc.visible.all(axis=0)
    uv1, uv2 = sc.uv[0, vis], sc.uv[1, vis]
    a = solve("eight_point", uv1, uv2, cam.K)
    b = solve("eight_point", uv1, uv2, cam.K, EightPointOptions(method="opencv"))
    assert a.ok and b.ok
    d = a.R_cam2_from_cam1 @ b.R_cam2_from_cam1.T
    assert np.degrees(np.arccos(np.clip((np.trace(d) - 1) / 2, -1, 1))) < 0.1 * cam.cpar_deg_per_px
    bad = solve("eight_point", uv1[:7], uv2[:7], cam.K, EightPointOptions(method="opencv"))
    assert not bad.ok and "too few" in bad.reason


def test_closed_form_rotation_from_essential_matches_the_svd():
    """E -> R without an SVD (cofactors, closest essential matrix in closed form) = the textbook U W V^T."""
    from evaluation.rotation.linear import rotation_from_essential as closed_form
    from evaluation.rotation.linear import rotations_from_essential

    rng = np.random.default_rng(4)
    Es, refs = [], []
    for k in range(20):
        R = cv2.Rodrigues(rng.normal(size=3) * (0.02 if k % 2 else 1.0))[0]
        E = skew(rng.normal(size=3)) @ R
        U, s, Vt = np.linalg.svd(E)
        E = (U * [s[0] * rng.uniform(0.5, 2.0), s[1], 0.0]) @ Vt * rng.choice([-1.0, 1.0])  # unequal, rank 2
        Rs, _ = essential_rotation_candidates(E)
        ref = Rs[closest_to_identity(Rs)]
        got, angles = closed_form(E)
        assert np.abs(got - ref).max() < 1e-12
        assert np.abs(got @ got.T - np.eye(3)).max() < 1e-13 and np.isclose(np.linalg.det(got), 1.0)
        assert np.isclose(min(angles), np.degrees(rotation_angle_rad(ref)), atol=1e-9)
        Es.append(E)
        refs.append(ref)
    batch, ang = rotations_from_essential(np.array(Es))
    assert np.abs(batch - np.array(refs)).max() < 1e-12 and ang.shape == (20, 2)
    # rank < 2 determines no rotation: None, not NaN
    assert closed_form(np.outer([1.0, 2.0, 3.0], [0.0, 1.0, 0.0]))[0] is None
    assert np.isnan(rotations_from_essential(np.zeros((1, 3, 3)))[0]).all()
    # a full-rank matrix (not produced by the solvers) falls back to the SVD
    M = rng.normal(size=(3, 3))
    Rs, _ = essential_rotation_candidates(M)
    assert np.abs(closed_form(M)[0] - Rs[closest_to_identity(Rs)]).max() < 1e-12


def _relative_import_graph(package):
    """Module -> modules of the same package it imports (``from .x import``, anywhere in the file, also
    inside functions: a deferred import still ties the two modules together)."""
    import ast
    import importlib
    from pathlib import Path

    root = Path(importlib.import_module(package).__file__).parent
    graph = {}
    for f in root.glob("*.py"):
        mods = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
                mods.add(node.module.split(".")[0])
        graph[f.stem] = mods
    return graph


def _reaches(graph, a, b, seen=()):
    return any(m == b or (m not in seen and _reaches(graph, m, b, (*seen, m))) for m in graph.get(a, ()))


@pytest.mark.parametrize(("package", "pair"), [("evaluation.rotation", ("robust", "solvers")),
                                               ("evaluation.direction", ("study13", "cli"))])
def test_modules_import_without_a_circle(package, pair):
    """Issue 15 item 5: robust.py <-> solvers.py and direction/cli.py <-> study13.py used to import each
    other; no module of either package reaches itself through its relative imports."""
    graph = _relative_import_graph(package)
    lower, upper = pair
    assert lower in graph and upper in graph
    assert _reaches(graph, upper, lower)  # the one direction that is allowed (the graph sees the edge)
    assert not _reaches(graph, lower, upper), graph[lower]
    assert not [m for m in graph if _reaches(graph, m, m)]


def test_photographs_with_a_known_rotation():
    """Real SIFT matches (Middlebury Motorcycle, right photo rotated by a known R): MLESAC at least as
    accurate as OpenCV's USAC_MAGSAC F, the default five point at pycolmap's level (bench: 10 pairs)."""
    from evaluation.rotation.photos import motorcycle_pairs

    err = {k: [] for k in ("mlesac", "magsac_F", "five_point", "pycolmap_E")}
    for p in motorcycle_pairs(3, seed=1):
        K = p.K
        assert len(p.uv1) > 500

        def e(R, p=p):
            return float(np.degrees(rotation_angle_rad(R @ p.R_cam2_from_cam1.T)))
        err["mlesac"].append(e(solve("mlesac", p.uv1, p.uv2, K, RobustOptions(sigma_px=0.5)).R_cam2_from_cam1))
        cv2.setRNGSeed(0)
        F, _ = cv2.findFundamentalMat(p.uv1, p.uv2, cv2.USAC_MAGSAC, 1.0, 0.999, 10000)
        err["magsac_F"].append(e(rotation_from_essential(K.T @ F[:3] @ K)[0]))
        err["five_point"].append(e(solve("five_point", p.uv1, p.uv2, K).R_cam2_from_cam1))
        r = solve("five_point", p.uv1, p.uv2, K, FivePointOptions(backend="pycolmap"))
        err["pycolmap_E"].append(e(r.R_cam2_from_cam1))
    med = {k: float(np.median(v)) for k, v in err.items()}
    assert med["mlesac"] <= med["magsac_F"], med
    assert med["five_point"] <= 1.5 * med["pycolmap_E"] + 0.005, med
    assert max(max(err["mlesac"]), max(err["five_point"])) < 0.1, err
