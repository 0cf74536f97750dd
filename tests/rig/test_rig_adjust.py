"""The rig term in the adjuster against independent references: cv2.stereoCalibrate on the same
corners (CALIB_FIX_INTRINSIC and jointly), the simulation's truth (posterior sigmas), E and F
against cv2's, and the rectification against the geometry it must produce (equal rows).

Every test here solves the same problem shape (2 cameras, 12 frames, 1296 corners), so the
adjuster compiles once for the module."""

import numpy as np
import pytest

from jaxcal.calib.checkerboard import Board
from jaxcal.rig.adjust import RigObservations, adjust_rig
from jaxcal.rig.synthetic import simulate_rig, stereo_extrinsics

cv2 = pytest.importorskip("cv2")

K_TRUE = np.array([[800.0, 805.0, 640.0, 360.0, -0.10, 0.05, 0.001, -0.0005],
                   [790.0, 792.0, 650.0, 350.0, -0.12, 0.06, -0.001, 0.0005]])
SIZE = (1280, 720)
CRIT = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 500, 1e-16)


@pytest.fixture(scope="module")
def sim():
    s = simulate_rig("OPENCV", K_TRUE, [SIZE, SIZE], stereo_extrinsics(seed=0), Board(),
                     num_frames=12, seed=1, noise_px=0.3, min_points=54)
    # float32 pixels, so that cv2 (which stores them as float32) and jaxcal see the same data
    s.obs.pixels = s.obs.pixels.astype(np.float32).astype(np.float64)
    return s


def _cv(K):
    k = np.array([[K[0], 0, K[2]], [0, K[1], K[3]], [0, 0, 1.0]])
    return k, np.array([K[4], K[5], K[6], K[7], 0.0])


def _per_frame(sim, c):
    o = sim.obs
    return [o.pixels[(o.camera == c) & (o.frame == f)].astype(np.float32).reshape(-1, 1, 2)
            for f in range(len(sim.rig_from_board_R))]


def _stereo_calibrate(sim, K, flags):
    obj = [sim.obs.points[(sim.obs.camera == 0) & (sim.obs.frame == f)].astype(np.float32)
           for f in range(len(sim.rig_from_board_R))]
    K1, D1 = _cv(K[0])
    K2, D2 = _cv(K[1])
    return cv2.stereoCalibrate(obj, _per_frame(sim, 0), _per_frame(sim, 1), K1, D1, K2, D2, SIZE,
                               flags=flags, criteria=CRIT)


def _start(sim, K, seed=5):
    """Initial values near the truth: rotations off by ~2 mrad, translations by ~2 mm."""
    rng = np.random.default_rng(seed)

    def jitter(R, t):
        dR = np.stack([cv2.Rodrigues(rng.normal(0, 2e-3, 3))[0] for _ in range(len(R))])
        return dR @ R, t + rng.normal(0, 2e-3, t.shape)

    Rs, ts = jitter(sim.sensor_from_rig_R, sim.sensor_from_rig_t)
    Rs[0], ts[0] = np.eye(3), np.zeros(3)
    return K, (Rs, ts), jitter(sim.rig_from_board_R, sim.rig_from_board_t)


def _rot_err(Ra, Rb) -> np.ndarray:
    return cv2.Rodrigues(Ra @ Rb.T)[0].ravel()


@pytest.fixture(scope="module")
def joint(sim):
    K0 = K_TRUE * np.array([1.01, 0.99, 1.0, 1.0, 0.9, 1.1, 1.0, 1.0]) + np.array([0, 0, 3, -2, 0, 0, 0, 0])
    sol, res = adjust_rig("OPENCV", *_start(sim, K0), sim.obs)
    ref = _stereo_calibrate(sim, K0, cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_K3)
    return sol, res, ref


@pytest.mark.opencv
def test_fixed_intrinsics_match_cv2_stereo_calibrate(sim):
    sol, res = adjust_rig("OPENCV", *_start(sim, K_TRUE), sim.obs, fix_intrinsics=True)
    assert res.summary.success, res.summary.brief()
    np.testing.assert_array_equal(sol.intrinsics, K_TRUE)  # held: bitwise
    rms, *_, R, T, E, F = _stereo_calibrate(sim, K_TRUE, cv2.CALIB_FIX_INTRINSIC)
    assert np.linalg.norm(_rot_err(sol.sensor_from_rig_R[1], R)) < 1e-6
    assert np.linalg.norm(sol.sensor_from_rig_t[1] - T.ravel()) < 1e-6 * np.linalg.norm(T)
    assert abs(sol.rms_px - rms) < 0.01 * rms, (sol.rms_px, rms)


@pytest.mark.opencv
def test_joint_refinement_matches_cv2_stereo_calibrate(sim, joint):
    sol, res, (rms, K1, D1, K2, D2, R, T, E, F) = joint
    assert res.summary.success, res.summary.brief()
    assert np.linalg.norm(_rot_err(sol.sensor_from_rig_R[1], R)) < 1e-6
    # translation: 4e-6 relative apart on this session, along the weakly determined tz
    # (sigma 0.9 mm; the gap is 5e-4 sigma), where cv2's LM stops short: at cv2's solution
    # (its intrinsics and R, T held, board poses refitted) the cost is higher than ours
    assert np.linalg.norm(sol.sensor_from_rig_t[1] - T.ravel()) < 1e-5 * np.linalg.norm(T)
    assert abs(sol.rms_px - rms) < 0.01 * rms, (sol.rms_px, rms)
    theirs = []
    for c, (K, D) in enumerate(((K1, D1), (K2, D2))):
        ours = sol.intrinsics[c]
        theirs.append(np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *D.ravel()[:4]]))
        idx = [sol.labels.index(f"camera{c}.{n}") for n in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")]
        sig = np.sqrt(np.diag(sol.covariance)[idx])
        # the same flat valley: within 1 % of a posterior sigma (cx 0.005 px of 1 px here)
        assert np.all(np.abs(ours - theirs[c]) < 0.01 * sig), (c, (ours - theirs[c]) / sig)
    theirs = np.stack(theirs)
    _, ext, frames = _start(sim, theirs)
    ext[0][1], ext[1][1] = R, T.ravel()
    at_cv2, _ = adjust_rig("OPENCV", theirs, ext, frames, sim.obs, fix_intrinsics=True,
                           fixed_sensors=(1,))
    assert sol.rms_px <= at_cv2.rms_px * (1 + 1e-12), (sol.rms_px, at_cv2.rms_px)


def test_joint_refinement_recovers_the_truth_within_3_sigma(sim, joint):
    sol = joint[0]
    sw, st = sol.extrinsic_sigmas(1)
    assert np.all(sw > 0) and np.all(st > 0)
    # omega is the left increment: R_est = exp(omega) R_true
    z_rot = _rot_err(sol.sensor_from_rig_R[1], sim.sensor_from_rig_R[1]) / sw
    z_t = (sol.sensor_from_rig_t[1] - sim.sensor_from_rig_t[1]) / st
    assert np.all(np.abs(z_rot) < 3) and np.all(np.abs(z_t) < 3), (z_rot, z_t)
    names = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")
    for c in range(2):
        idx = [sol.labels.index(f"camera{c}.{n}") for n in names]
        s = np.sqrt(np.diag(sol.covariance)[idx])
        z = (sol.intrinsics[c] - K_TRUE[c]) / s
        assert np.all(np.abs(z) < 3), (c, z)


def test_held_reference_and_fixed_sensor_come_back_unchanged(sim):
    K, ext, frames = _start(sim, K_TRUE)
    sol, res = adjust_rig("OPENCV", K, ext, frames, sim.obs, fixed_sensors=(1,), fix_intrinsics=("k1",))
    assert res.summary.success
    np.testing.assert_array_equal(sol.sensor_from_rig_t[0], 0.0)
    np.testing.assert_array_equal(sol.sensor_from_rig_t[1], ext[1][1])
    np.testing.assert_array_equal(sol.intrinsics[:, 4], K_TRUE[:, 4])
    assert np.all(sol.extrinsic_sigmas(1)[1] == 0)


def test_baseline_prior_pulls_the_baseline(sim):
    """A measured lever arm 5 mm longer than the truth at 0.1 mm pulls the baseline to it."""
    K, ext, frames = _start(sim, K_TRUE)
    b_true = np.linalg.norm(sim.sensor_from_rig_R[1].T @ sim.sensor_from_rig_t[1])
    sol, res = adjust_rig("OPENCV", K, ext, frames, sim.obs, fix_intrinsics=True,
                          baseline_priors=((0, 1, b_true + 0.005, 1e-4),))
    assert res.summary.success
    b = np.linalg.norm(sol.sensor_from_rig_R[1].T @ sol.sensor_from_rig_t[1])
    assert abs(b - (b_true + 0.005)) < 1e-3


def test_e_and_f_and_rectification_against_the_geometry(sim, joint):
    """E, F of the pair equal cv2.stereoCalibrate's (closed forms from R, T, K); the
    rectification (cv2.stereoRectify on the adjusted values) puts noise-free corners of both
    cameras on the same row."""
    from jaxcal.rig.calibrate import essential, fundamental
    from jaxcal.rig.outputs import relative_pose, stereo_rectification

    sol, _, (rms, K1, D1, K2, D2, R, T, E, F) = joint
    # our closed forms on cv2's R, T, K give cv2's E and F (same convention x2 = R x1 + T)
    np.testing.assert_allclose(essential(R, T.ravel()), E, atol=1e-12)
    Fo = fundamental(K1, K2, R, T.ravel())
    np.testing.assert_allclose(Fo / Fo[2, 2], F / F[2, 2], rtol=1e-9, atol=1e-12)
    rc = _FakeRig(sol)
    st = stereo_rectification(rc, 0, 1)
    Rr, Tr = relative_pose(rc, 0, 1)
    np.testing.assert_allclose(essential(Rr, Tr), st["E"], atol=1e-15)
    np.testing.assert_allclose(fundamental(st["K1"], st["K2"], Rr, Tr), st["F"], atol=1e-15)
    # noise-free corners through the adjusted cameras: x2^T F x1 = 0 and equal rectified rows
    o = sim.obs
    from jaxcal.rig.adjust import project_rig

    u = [project_rig("OPENCV", sol.intrinsics, sol.sensor_from_rig_R, sol.sensor_from_rig_t,
                     sol.rig_from_board_R, sol.rig_from_board_t, np.full(54 * 12, c),
                     o.frame[o.camera == 0], o.points[o.camera == 0]) for c in (0, 1)]
    r1 = cv2.undistortPoints(u[0].reshape(-1, 1, 2), st["K1"], st["D1"], None, st["R1"], st["P1"],
                             CRIT).reshape(-1, 2)
    r2 = cv2.undistortPoints(u[1].reshape(-1, 1, 2), st["K2"], st["D2"], None, st["R2"], st["P2"],
                             CRIT).reshape(-1, 2)
    assert np.max(np.abs(r1[:, 1] - r2[:, 1])) < 1e-6
    # Q reprojects disparity to the rig's first camera's rectified frame: depth = f B / d
    disp = r1[:, 0] - r2[:, 0]
    pts = cv2.perspectiveTransform(np.stack([r1[:, 0], r1[:, 1], disp], 1).reshape(-1, 1, 3), st["Q"])
    X_rect = pts.reshape(-1, 3)
    Rb, tb = sol.rig_from_board_R[o.frame[o.camera == 0]], sol.rig_from_board_t[o.frame[o.camera == 0]]
    X_cam1 = np.einsum("nij,nj->ni", Rb, o.points[o.camera == 0]) + tb
    np.testing.assert_allclose(X_rect, X_cam1 @ st["R1"].T, atol=1e-6)


class _FakeRig:
    """The parts of a RigCalibration that stereo_rectification reads."""

    def __init__(self, sol):
        self.solution = sol
        self.model = "OPENCV"
        self.sizes = [SIZE, SIZE]

    def sensor_from_rig(self, c):
        return self.solution.sensor_from_rig_R[c], self.solution.sensor_from_rig_t[c]


def test_no_weight_rows_change_nothing(sim):
    """Rows with infinite sigma carry no information (same solution as without them)."""
    K, ext, frames = _start(sim, K_TRUE)
    o = sim.obs
    sig = np.ones(len(o))
    sig[:54] = np.inf  # frame 0, camera 0
    a, _ = adjust_rig("OPENCV", K, ext, frames, RigObservations(o.camera, o.frame, o.points, o.pixels, sig),
                      fix_intrinsics=True)
    k = np.arange(54, len(o))
    b, _ = adjust_rig("OPENCV", K, ext, frames, RigObservations(o.camera[k], o.frame[k], o.points[k],
                                                               o.pixels[k]),
                      fix_intrinsics=True)
    np.testing.assert_allclose(a.sensor_from_rig_t, b.sensor_from_rig_t, atol=1e-10)


@pytest.mark.slow  # passes alone in 5 s; inside the full suite XLA:CPU's compile of the jacfwd
# reference hung for good twice (main thread in a futex in backend_compile_and_load)
def test_term_jacobian_equals_jacfwd_of_the_composed_residual(sim):
    """The chain-rule Jacobian (through the solver's kernel) equals jax.jacfwd of the composed
    residual at non-zero increments (left Jacobians of both blocks exercised)."""
    import types

    import jax.numpy as jnp

    from jaxcal.ba.data import Frame
    from jaxcal.geometry import so3
    from jaxcal.rig.term import RigReprojection

    o = sim.obs
    k = np.arange(0, len(o), 37)
    C, F = 2, len(sim.rig_from_board_R)
    rng = np.random.default_rng(1)
    R0 = jnp.asarray(np.concatenate([sim.sensor_from_rig_R, sim.rig_from_board_R]))
    rot = jnp.asarray(rng.normal(0, 0.05, (C + F, 3)))
    fr = Frame(intrinsics=jnp.asarray(K_TRUE), R=so3.exp(rot) @ R0,
               t=jnp.asarray(np.concatenate([sim.sensor_from_rig_t, sim.rig_from_board_t])),
               X=jnp.zeros((1, 3)), R0=R0, rot=rot)
    st = types.SimpleNamespace(model="OPENCV", intr_cols=(0, 1, 2, 3, 4, 5, 6, 7), n_img=C + F, k=8)
    term = RigReprojection(pixels=jnp.asarray(o.pixels[k]), points=jnp.asarray(o.points[k]),
                           weight=jnp.full(len(k), 2.0), sensor=jnp.asarray(o.camera[k], jnp.int32),
                           group=jnp.asarray(o.camera[k], jnp.int32),
                           frame=jnp.asarray(C + o.frame[k], jnp.int32))
    import jax

    a = jax.jit(lambda t, f: t.linearize(st, f))(term, fr)
    b = jax.jit(lambda t, f: t.linearize_jacfwd(st, f))(term, fr)
    np.testing.assert_allclose(a.residual, b.residual, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(jax.jit(lambda t, f: t.residual(st, f))(term, fr), b.residual,
                               rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(a.cam_jac, b.cam_jac, rtol=1e-9, atol=1e-7)
    np.testing.assert_array_equal(a.cam_cols, b.cam_cols)
