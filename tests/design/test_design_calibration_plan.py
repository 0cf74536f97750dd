"""Calibration planning: the predicted intrinsic covariance (jaxcal.ba.solve on the noise-free
plan) equals the one built from cv2.projectPoints' own Jacobians, agrees with
cv2.calibrateCameraExtended's stdDeviationsIntrinsics on noisy corners, and with the spread of
simulated calibrations (few trials here, many with -m slow); the next-best pose's score is
the cv2-Jacobian objective of the plan with that pose added; board size against the footprint
closed form; the CLI's outputs and bad input.

Every fast test uses one plan (640x480, f 600 px, 9x6 board, 0.4-0.8 m: 22 poses), so the
adjuster compiles once."""

import json

import numpy as np
import pytest

from jaxcal.cli import main
from jaxcal.design import calibration_plan as cp

cv2 = pytest.importorskip("cv2")

W, H, F = 640, 480, 600.0
TARGET = "chessboard:9x6:0.025"
DIST = (0.4, 0.8)


@pytest.fixture(scope="module")
def plan():
    params = cp.camera_params(W, H, focal_px=F)
    board = cp.parse_target(TARGET)
    return cp.make_plan("OPENCV", params, W, H, board, cp.default_poses(W, H, DIST), noise_px=0.2)


@pytest.fixture(scope="module")
def predicted(plan):
    return cp.predict(plan)


def _cv2_information(plan, R, t):
    """Per-view intrinsic information (pose eliminated) from cv2.projectPoints' Jacobian:
    columns rvec 3, tvec 3, f 2, c 2, dist 4 (k1 k2 p1 p2) = the OPENCV parameter order."""
    K = np.array([[plan.params[0], 0, plan.params[2]], [0, plan.params[1], plan.params[3]], [0, 0, 1]])
    dist = np.asarray(plan.params[4:8])
    obj = plan.board.object_points()
    out = []
    for Rv, tv in zip(R, t):
        rvec, _ = cv2.Rodrigues(Rv)
        _, J = cv2.projectPoints(obj, rvec, tv, K, dist)
        Jp, Ji = J[:, :6], J[:, 6:14]
        A, B, P = Ji.T @ Ji, Ji.T @ Jp, Jp.T @ Jp
        out.append(A - B @ np.linalg.solve(P, B.T))
    return np.array(out)


def test_default_plan_has_the_guides_pattern_in_view(plan):
    assert plan.num_views == 22
    labels = set(plan.labels)
    assert {"near-centre", "far-top-left", "far-bottom-right", "far-left", "near-centre-tilt+x"} <= labels
    for R, t in zip(plan.rotation, plan.translation):
        assert cp.in_view(plan.model, plan.params, W, H, plan.board, R, t)
    # tilts: the board normal leaves the viewing ray by ~40 deg in the tilted centre views
    i = plan.labels.index("far-centre-tilt+y")
    ray = cp._ray(plan.model, plan.params, plan.poses[i].u, plan.poses[i].v)
    assert np.degrees(np.arccos(abs(plan.rotation[i][:, 2] @ ray))) == pytest.approx(40.0, abs=1e-6)


def test_prediction_equals_the_covariance_from_cv2_projectpoints_jacobians(plan, predicted):
    assert predicted["source"] == "jaxcal.ba.solve covariance"
    assert predicted["names"] == ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"]
    C_cv2 = plan.noise_px ** 2 * np.linalg.inv(_cv2_information(plan, plan.rotation, plan.translation).sum(0))
    np.testing.assert_allclose(predicted["sigma"], np.sqrt(np.diag(C_cv2)), rtol=1e-5)
    np.testing.assert_allclose(predicted["covariance"], C_cv2, rtol=1e-4,
                               atol=1e-6 * np.sqrt(np.outer(np.diag(C_cv2), np.diag(C_cv2))).max())
    # and the per-view information used for next-best-pose scoring sums to the same
    C_views = plan.noise_px ** 2 * np.linalg.inv(cp.view_information(plan).sum(0))
    np.testing.assert_allclose(np.sqrt(np.diag(C_views)), predicted["sigma"], rtol=1e-6)


def test_prediction_agrees_with_cv2_calibrate_std_deviations_on_noisy_corners(plan, predicted):
    rng = np.random.default_rng(3)
    px = plan.pixels() + rng.normal(0, plan.noise_px, (plan.num_views, plan.board.num_points, 2))
    obj = [plan.board.object_points().astype(np.float32)] * plan.num_views
    img = [p.astype(np.float32) for p in px]
    K0 = np.array([[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1]])
    out = cv2.calibrateCameraExtended(obj, img, (W, H), K0.copy(), np.zeros(5), flags=(
        cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_K3),
        criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    std = np.asarray(out[5]).ravel()[[0, 1, 2, 3, 4, 5, 6, 7]]
    # cv2 scales by its own sigma0 estimate (noise 0.2 px): within 10 %
    np.testing.assert_allclose(std / predicted["sigma"], 1.0, atol=0.1)


def test_few_simulated_calibrations_scatter_like_the_prediction(plan, predicted):
    mc = cp.monte_carlo(plan, trials=8, seed=1)
    ratio = mc["sigma"] / predicted["sigma"]
    # 8 trials: each sample sigma is within ~+-30 % (1 sigma); the pooled ratio much closer
    assert 0.6 < np.sqrt(np.mean(ratio ** 2)) < 1.4
    assert np.all((ratio > 0.3) & (ratio < 2.0))
    # no bias beyond the scatter (the solves converge to the noisy minimum, not elsewhere)
    assert np.all(np.abs(mc["mean_error"]) < 3 * predicted["sigma"])


@pytest.mark.slow
def test_monte_carlo_spread_within_20_percent_of_the_prediction(plan, predicted):
    mc = cp.monte_carlo(plan, trials=150, seed=7)
    ratio = mc["sigma"] / predicted["sigma"]
    assert np.all(np.abs(ratio - 1) < 0.2), dict(zip(mc["names"], ratio.round(3)))


def test_next_best_pose_score_is_the_cv2_objective_with_that_pose_added(plan):
    cands = cp.candidate_poses(W, H, DIST)
    nb = cp.next_best_pose(plan, cands)
    S = _cv2_information(plan, np.concatenate([plan.rotation, nb["R"][None]]),
                         np.concatenate([plan.translation, nb["t"][None]])).sum(0)
    after = cp.objective_value(plan, plan.noise_px ** 2 * np.linalg.inv(S))
    assert nb["after"] == pytest.approx(after, rel=1e-6)
    assert nb["after"] < nb["before"]
    assert nb["num_candidates"] >= 40  # placed in view, not just the few that fit as aimed
    # another candidate scores no better (recomputed independently)
    _, R, t = cp.place(plan.model, plan.params, W, H, plan.board, cands[0], max_distance_factor=1.5)
    S0 = _cv2_information(plan, np.concatenate([plan.rotation, R[None]]),
                          np.concatenate([plan.translation, t[None]])).sum(0)
    assert nb["after"] <= cp.objective_value(plan, plan.noise_px ** 2 * np.linalg.inv(S0)) + 1e-12


def test_board_recommendation_follows_the_footprint_closed_form(plan):
    rec = cp.board_recommendation(plan, plan.board, DIST)
    # footprint at d: d * 640 / 600 m wide; board long side 10 squares x 25 mm
    assert rec["board_long_side_m"] == pytest.approx(0.25)
    assert rec["fraction_of_image"]["near"] == pytest.approx(0.25 / (0.4 * W / F))
    assert rec["fraction_of_image"]["far"] == pytest.approx(0.25 / (0.8 * W / F))
    assert rec["recommended_long_side_m"]["min"] == pytest.approx(0.2 * 0.8 * W / F)
    assert rec["recommended_long_side_m"]["max"] == pytest.approx(0.6 * 0.4 * W / F)
    assert rec["ok"] and not rec["notes"]
    small = cp.board_recommendation(plan, cp.parse_target("chessboard:9x6:0.005"), (1.0, 3.0))
    assert not small["ok"] and any("too wide" in n or "only" in n for n in small["notes"])
    assert any("px at 3 m" in n for n in small["notes"])


def test_fov_gives_the_pinhole_focal():
    p = cp.camera_params(1920, 1080, fov_deg=90.0)
    assert p[0] == pytest.approx(960.0) and p[2] == pytest.approx(959.5) and p[3] == pytest.approx(539.5)


def test_cli_writes_plan_report_and_coverage(tmp_path, predicted, capsys):
    out = tmp_path / "plan"
    # calibrate's own target options (metres), the same board as TARGET
    assert main(["plan-calibration", "--camera", f"{W}x{H}", "--focal-px", str(F), "--pattern", "chessboard",
                 "--inner-corners", "9x6", "--square", "0.025", "--distance", "0.4:0.8", "--out", str(out)]) == 0
    r = json.loads((out / "plan.json").read_text())
    np.testing.assert_allclose(r["predicted"]["sigma"], predicted["sigma"], rtol=1e-9)
    assert len(r["poses"]) == 22 and r["next_best"]["reduction_pct"] > 0
    assert (out / "coverage.png").read_bytes()[:4] == b"\x89PNG"
    assert "Next-best pose" in (out / "report.md").read_text()
    assert "predicted sigma: fx" in capsys.readouterr().out


def test_poses_csv_is_read_and_an_out_of_view_pose_is_named(tmp_path, plan):
    good = tmp_path / "poses.csv"
    good.write_text("label,u_px,v_px,distance_m,tilt_x_deg,tilt_y_deg\n"
                    "a,320,240,0.6,0,0\nb,300,200,0.6,30,0\nc,340,260,0.7,0,-30\n")
    poses = cp.read_poses(good)
    assert [p.label for p in poses] == ["a", "b", "c"] and poses[1].tilt_x_deg == 30
    p3 = cp.make_plan("OPENCV", plan.params, W, H, plan.board, poses, place_poses=False)
    R, t = cp.pose_matrix("OPENCV", plan.params, plan.board, poses[0])
    np.testing.assert_allclose(p3.rotation[0], R)
    far_out = cp.PlannedPose("edge", 5, 5, 0.4)
    with pytest.raises(ValueError, match="pose edge: the board is not wholly in view"):
        cp.make_plan("OPENCV", plan.params, W, H, plan.board, poses + [far_out], place_poses=False)
    bad = tmp_path / "bad.csv"
    bad.write_text("label,u_px,v_px,distance_m,tilt_x_deg,tilt_y_deg\na,320,240,zero,0,0\n")
    with pytest.raises(ValueError, match=r"bad.csv:2: expected numbers"):
        cp.read_poses(bad)


@pytest.mark.parametrize("argv,needle", [
    (["--camera", "640", "--focal-px", "600"], "--camera must look like COLSxROWS"),
    (["--camera", "640x480", "--focal-px", "600", "--distance", "0.8:0.4"], "0 < NEAR <= FAR"),
    (["--camera", "640x480", "--focal-px", "600", "--distance", "far"], "--distance must be NEAR[:FAR]"),
    (["--camera", "640x480", "--fov-deg", "200"], "--fov-deg must lie in (0, 180)"),
    (["--camera", "640x480", "--focal-px", "600", "--target", "chessboard:9x6"], "--target must look like"),
    (["--camera", "640x480", "--focal-px", "600", "--target", "chessboard:9x6:0.2"], "does not fit"),
    (["--camera", "640x480", "--focal-px", "600", "--noise-px", "0"], "--noise-px must be positive"),
    (["--camera", "640x480", "--focal-px", "600", "--objective", "sigma:k3"], "k3 is not a free parameter"),
    (["--camera", "640x480", "--focal-px", "600", "--fix", "k9"], "k9"),
    (["--camera", "640x480", "--focal-px", "600", "--pattern", "chessboard", "--square", "0.025"],
     "--pattern chessboard needs --inner-corners"),
    (["--camera", "640x480", "--focal-px", "600", "--pattern", "chessboard", "--target", TARGET],
     "one of the two"),
])
def test_bad_input_is_one_line(tmp_path, capsys, argv, needle):
    args = dict(zip(argv[::2], argv[1::2]))
    if "--pattern" not in args:
        args.setdefault("--target", TARGET)
    args.setdefault("--distance", "0.4:0.8")
    flat = [x for kv in args.items() for x in kv]
    out = tmp_path / "o"
    assert main(["plan-calibration", *flat, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_frontal_views_at_the_centre_are_a_singular_plan(plan):
    """Boards facing the camera at the frame centre, only the distance varying: f and the
    distances are confounded; the solver's singular normal matrix becomes a clear error
    (22 poses: the same compiled solve as the default plan)."""
    poses = [cp.PlannedPose(f"p{i}", (W - 1) / 2, (H - 1) / 2, d) for i, d in enumerate(np.linspace(0.4, 0.8, 22))]
    frontal = cp.make_plan("OPENCV", plan.params, W, H, plan.board, poses, place_poses=False)
    with pytest.raises(ValueError, match="do not determine the intrinsics"):
        cp.predict(frontal)


def test_target_sidecar_is_a_plan_target(tmp_path):
    from jaxcal.design.target import make_target, write_target

    _, side = write_target(make_target("charuco", (5, 7), 30.0, marker_mm=22.0), tmp_path / "b.svg")
    b = cp.parse_target(str(side))
    assert (b.pattern, b.cols, b.rows, b.square_m, b.marker_m, b.dictionary) == (
        "charuco", 4, 6, 0.03, 0.022, "DICT_6X6_250")
    assert b == cp.parse_target("charuco:5x7:0.03:0.022")
