"""COLMAP 4 rigs inside the bundle adjustment (`jaxcal.ba.RigLayout`): the composed-pose
Jacobian against jax.jacfwd, the adjustment against pycolmap's (Ceres) with the same rig
settings, truth recovery, held sensors, the written model, and bad input."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")

from jaxcal import ba  # noqa: E402
from jaxcal.io.colmap import read_colmap, write_colmap  # noqa: E402

PARAMS = [900.0, 512.0, 384.0, 0.05]
OPTS = ba.SolveOptions(ftol=1e-14, xtol=1e-14, gtol=0.0, covariance=False)


def _rig_model(seed=3, noise=True, rigs=2, cams=2, frames=4, points=60):
    o = pycolmap.SyntheticDatasetOptions(
        num_rigs=rigs, num_cameras_per_rig=cams, num_frames_per_rig=frames, num_points3D=points,
        camera_model_id=pycolmap.CameraModelId.SIMPLE_RADIAL, camera_params=PARAMS,
        camera_width=1024, camera_height=768)
    pycolmap.set_random_seed(seed)
    truth = pycolmap.synthesize_dataset(o)
    rec = pycolmap.Reconstruction(truth)
    if noise:
        pycolmap.synthesize_noise(pycolmap.SyntheticNoiseOptions(
            point2D_stddev=0.5, point3D_stddev=0.02, rig_from_world_rotation_stddev=0.3,
            rig_from_world_translation_stddev=0.02), rec)
    return truth, rec


def _gauge(p):
    """COLMAP's TWO_CAMS_FROM_WORLD images: the first reference-sensor image, then the next
    reference-sensor image in another frame."""
    rig = p.rig
    ref = [i for i in range(p.num_images) if rig.sensor_is_ref[rig.image_sensor[i]]]
    i2 = next(i for i in ref if rig.image_frame[i] != rig.image_frame[ref[0]])
    return ba.Gauge.first_pose_and_scale(ref[0], i2)


@pytest.fixture(scope="module")
def noisy():
    truth, rec = _rig_model()
    return truth, rec, read_colmap(rec)


def test_read_builds_the_rig_layout_and_composes_colmaps_poses(noisy):
    truth, rec, p = noisy
    rig = p.rig
    assert p.num_images == 16 and rig.num_frames == 8 and rig.num_sensors == 4
    assert rig.sensor_is_ref.sum() == 2 and not rig.sensor_free[rig.sensor_is_ref].any()
    q, t = rig.compose()
    np.testing.assert_allclose(t, p.translation, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(q * p.quat_wxyz, 1)), 1.0, atol=1e-12)
    assert read_colmap(rec, rigs=False).rig is None


def _jacobian_error(term, st, y, data):
    """max |J_term - jacfwd| / max |jacfwd| over the flat camera-side columns, at y."""
    from jaxcal.ba.data import frame

    tb = jax.jit(lambda y: term.linearize(st, frame(st, y, data)))(y)
    n_c = st.n_c

    def rows(dc):
        pose = dc[: 6 * st.n_img].reshape(st.n_img, 6)
        yd = type(y)(rot=y.rot + pose[:, :3], trans=y.trans + pose[:, 3:],
                     intr=y.intr + dc[6 * st.n_img:].reshape(st.n_cam, st.k), pts=y.pts)
        return term.residual(st, frame(st, yd, data))

    J = np.asarray(jax.jit(jax.jacfwd(rows))(jnp.zeros(n_c)))  # (n, r, n_c)
    n, r = J.shape[:2]
    dense = np.zeros((n, r, n_c + 1))
    cols, cam = np.asarray(tb.cam_cols), np.asarray(tb.cam_jac)
    for j in range(cols.shape[1]):
        np.add.at(dense, (np.arange(n), slice(None), cols[:, j]), cam[:, :, j])
    return np.max(np.abs(dense[:, :, :n_c] - J)) / np.max(np.abs(J))


def test_rig_jacobians_equal_jacfwd_of_the_composed_rows(noisy):
    from jaxcal.ba.adjustment import problem_data
    from jaxcal.ba.data import initial_unknowns
    from jaxcal.ba.plan import analyze
    from jaxcal.ba.terms import RigCameraPositionPrior

    _, _, p = noisy
    C = -np.einsum("nji,nj->ni", _matrices(p.quat_wxyz), p.translation)
    p = p.replace(position_prior_xyz=C + 0.01, position_prior_sigma=np.full(C.shape, 0.05))
    plan = analyze(p, ba.Refine(), ba.Gauge.controlled(), OPTS)
    st = plan.structure
    assert st.m == 12 + st.k and st.views == p.num_images and st.n_img == 12
    data = problem_data(plan, p)
    rng = np.random.default_rng(0)
    y = jax.tree_util.tree_map(lambda a: a + 1e-2 * rng.normal(size=a.shape),
                               initial_unknowns(st, data))
    assert _jacobian_error(data.reprojection, st, y, data) < 1e-9
    prior = next(t for t in data.priors if isinstance(t, RigCameraPositionPrior))
    assert _jacobian_error(prior, st, y, data) < 1e-9


def _matrices(q):
    from jaxcal.geometry import so3_np

    return so3_np.matrix_from_quat(np.asarray(q, np.float64))


def test_rig_position_priors_define_the_datum_and_recover_the_truth(noisy):
    """Noise-free images, RTK-like priors on every image's true projection centre, every
    frame and free sensor perturbed: Gauge.controlled() returns the truth in the world frame."""
    import dataclasses

    truth, _, _ = noisy
    p = read_colmap(truth)
    rig = p.rig
    C = -np.einsum("nji,nj->ni", _matrices(p.quat_wxyz), p.translation)
    rng = np.random.default_rng(2)
    fq = np.array([_qmul(_small_rot(rng), q) for q in rig.frame_quat_wxyz])
    start_rig = dataclasses.replace(rig, frame_quat_wxyz=fq,
                                    frame_translation=rig.frame_translation + 0.01 * rng.normal(
                                        size=rig.frame_translation.shape),
                                    sensor_translation=np.where(rig.sensor_free[:, None],
                                                                rig.sensor_translation + 0.005, 0.0))
    q, t = start_rig.compose()
    start = p.replace(rig=start_rig, quat_wxyz=q, translation=t, position_prior_xyz=C,
                      position_prior_sigma=np.full(C.shape, 0.01),
                      points=p.points + 0.005 * rng.normal(size=p.points.shape))
    r = ba.solve(start, refine=ba.Refine(intrinsics=()), gauge=ba.Gauge.controlled(), options=OPTS)
    assert r.summary.rms_px < 1e-7
    np.testing.assert_allclose(r.problem.rig.frame_translation, rig.frame_translation, atol=1e-8)
    np.testing.assert_allclose(r.problem.rig.sensor_translation, rig.sensor_translation, atol=1e-8)
    np.testing.assert_allclose(r.problem.points, p.points, atol=1e-8)


def _small_rot(rng, s=3e-3):
    from jaxcal.geometry import so3_np

    return so3_np.quat_from_axis_angle(rng.normal(scale=s, size=(1, 3)))[0]


def test_rig_adjustment_matches_pycolmap_with_refined_sensor_from_rig(tmp_path, noisy):
    from jaxcal.validate.colmap import crosscheck

    _, rec, _ = noisy
    src = tmp_path / "src"
    src.mkdir()
    rec.write_binary(str(src))
    rep = crosscheck(src, tmp_path / "out", progress=lambda m: None)
    failed = [(q["name"], q["difference"]) for q in rep["quantities"] if not q["pass"]]
    assert not failed and rep["all_pass"]
    names = [q["name"] for q in rep["quantities"]]
    assert sum("sensor_from_rig" in n for n in names) == 4  # 2 non-reference sensors x (R, t)
    fin = next(q for q in rep["quantities"] if q["name"].startswith("final cost"))
    assert fin["difference"] < 1e-10
    assert rep["info"]["rig"] == {"num_frames": 8, "num_sensors": 4, "refined_sensor_from_rig": 2}
    # the written model: pycolmap reads frames and sensor_from_rig whose composition is each
    # image's adjusted pose, at COLMAP's reprojection RMS
    from jaxcal.validate.colmap import reprojection_rms

    out = pycolmap.Reconstruction(str(tmp_path / "out" / "model"))
    rms = next(q for q in rep["quantities"] if q["name"].startswith("RMS"))
    np.testing.assert_allclose(reprojection_rms(out)[0], rms["jaxcal"], rtol=1e-9)
    assert json.loads((tmp_path / "out" / "crosscheck.json").read_text())["all_pass"] is True


def test_noise_free_rig_is_recovered_from_a_perturbed_start(noisy):
    truth, _, _ = noisy
    p_true = read_colmap(truth)
    rig = p_true.rig
    rng = np.random.default_rng(1)
    # perturb the free sensors, the frames and the points; the gauge frames stay
    from jaxcal.geometry import so3_np

    def nudge(q, t, s):
        dq = so3_np.quat_from_axis_angle(rng.normal(scale=s, size=(len(q), 3)))
        qn = np.array([_qmul(a, b) for a, b in zip(dq, q)])
        return qn, t + rng.normal(scale=s, size=t.shape)

    g = _gauge(p_true)
    sq, stt = rig.sensor_quat_wxyz.copy(), rig.sensor_translation.copy()
    free = rig.sensor_free
    sq[free], stt[free] = nudge(sq[free], stt[free], 5e-3)
    f0, f1 = rig.image_frame[g.image], rig.image_frame[g.scale_image]
    move = np.setdiff1d(np.arange(rig.num_frames), [f0, f1])
    fq, ft = rig.frame_quat_wxyz.copy(), rig.frame_translation.copy()
    fq[move], ft[move] = nudge(fq[move], ft[move], 5e-3)
    import dataclasses

    start_rig = dataclasses.replace(rig, sensor_quat_wxyz=sq, sensor_translation=stt,
                                    frame_quat_wxyz=fq, frame_translation=ft)
    q, t = start_rig.compose()
    start = p_true.replace(rig=start_rig, quat_wxyz=q, translation=t,
                           points=p_true.points + rng.normal(scale=5e-3, size=p_true.points.shape),
                           intrinsics=p_true.intrinsics * np.array([1.001, 1, 1, 1]))
    r = ba.solve(start, refine=ba.Refine(intrinsics=("f", "k")), gauge=g, options=OPTS)
    assert r.summary.rms_px < 1e-8
    out = r.problem.rig
    np.testing.assert_allclose(out.sensor_translation, rig.sensor_translation, atol=1e-8)
    np.testing.assert_allclose(np.abs(np.sum(out.sensor_quat_wxyz * rig.sensor_quat_wxyz, 1)), 1.0,
                               atol=1e-12)
    np.testing.assert_allclose(r.problem.points, p_true.points, atol=1e-7)
    np.testing.assert_allclose(r.problem.intrinsics, p_true.intrinsics, rtol=1e-9)


def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def test_held_sensors_come_back_bitwise_and_the_gauge_frame_is_held(noisy):
    import dataclasses

    _, _, p = noisy
    rig = dataclasses.replace(p.rig, sensor_free=np.zeros(p.rig.num_sensors, bool))
    g = _gauge(p)
    r = ba.solve(p.replace(rig=rig), refine=ba.Refine(intrinsics=("f", "k")), gauge=g,
                 options=OPTS)
    assert r.summary.success
    np.testing.assert_array_equal(r.problem.rig.sensor_quat_wxyz, p.rig.sensor_quat_wxyz)
    np.testing.assert_array_equal(r.problem.rig.sensor_translation, p.rig.sensor_translation)
    f0 = p.rig.image_frame[g.image]
    np.testing.assert_array_equal(r.problem.rig.frame_translation[f0], p.rig.frame_translation[f0])
    # held sensor_from_rig costs more than refined ones (it is a constrained minimum)
    r_free = ba.solve(p, refine=ba.Refine(intrinsics=("f", "k")), gauge=g, options=OPTS)
    assert r_free.summary.final_cost < r.summary.final_cost


def test_rig_bad_input_gets_one_clear_line(noisy):
    _, _, p = noisy
    g = _gauge(p)
    with pytest.raises(ValueError, match="sensor_free"):
        ba.solve(p, refine=ba.Refine(fixed_images=(0,)), gauge=g, options=OPTS)
    with pytest.raises(ValueError, match="does not take rig problems"):
        ba.solve(p, gauge=g, options=ba.SolveOptions(linear_solver="pcg"))
    with pytest.raises(ValueError, match="does not take rig problems"):
        ba.solve(p, gauge=ba.Gauge.inner(), options=OPTS)
    same = int(np.flatnonzero(p.rig.image_frame == p.rig.image_frame[0])[1])
    with pytest.raises(ValueError, match="same rig frame"):
        ba.solve(p, gauge=ba.Gauge.first_pose_and_scale(0, same), options=OPTS)
    with pytest.raises(ValueError, match="rig_from_world"):
        ba.solve(p.replace(translation=p.translation + 0.1), gauge=g, options=OPTS)


def test_written_model_round_trips_the_adjusted_rig(tmp_path, noisy):
    _, rec, _ = noisy
    src = tmp_path / "src"
    src.mkdir()
    rec.write_binary(str(src))
    p = read_colmap(src)
    r = ba.solve(p, refine=ba.Refine(intrinsics=("f", "k")), gauge=_gauge(p), options=OPTS)
    write_colmap(r.problem, tmp_path / "model", "bin")
    out = pycolmap.Reconstruction(str(tmp_path / "model"))
    back = read_colmap(out)
    np.testing.assert_allclose(back.rig.sensor_translation, r.problem.rig.sensor_translation,
                               atol=1e-12)
    np.testing.assert_allclose(back.translation, r.problem.translation, atol=1e-12)


@pytest.mark.slow  # CI time: a covariance solve plus a dense jacfwd (~16 s on 2 cores)
def test_rig_covariance_equals_the_dense_inverse_of_jacfwds_normal_matrix(noisy):
    """The posterior covariance of sensors, frames and intrinsics through the Schur
    complement vs sigma0^2 (J^T J)^-1 of the full Jacobian (jax.jacfwd over every free
    unknown, points included), both in the first_pose_and_scale datum."""
    from jaxcal.ba.adjustment import problem_data
    from jaxcal.ba.data import Unknowns, frame
    _, _, p = noisy
    g = _gauge(p)
    refine = ba.Refine(intrinsics=("f", "k"))
    r = ba.solve(p, refine=refine, gauge=g,
                 options=ba.SolveOptions(ftol=1e-14, xtol=1e-14, gtol=0.0))
    cc = r.camera_covariance()
    adj = r.problem
    plan = r._plan  # the solve's datum (its held scale component is chosen at the start)
    st = plan.structure
    data = problem_data(plan, adj)
    qb, tb = adj.rig.block_poses()
    cols = np.asarray(st.intr_cols)

    def residual(z):
        pose = z[: 6 * st.n_img].reshape(st.n_img, 6)
        intr = z[6 * st.n_img: st.n_c].reshape(st.n_cam, st.k)
        pts = z[st.n_c:].reshape(-1, 3)
        y = Unknowns(rot=pose[:, :3], trans=pose[:, 3:], intr=intr, pts=pts)
        return data.reprojection.residual(st, frame(st, y, data)).reshape(-1)

    z0 = np.concatenate([np.concatenate([np.zeros((st.n_img, 3)), tb], 1).reshape(-1),
                         np.asarray(adj.intrinsics)[:, cols].reshape(-1), adj.points.reshape(-1)])
    J = np.asarray(jax.jit(jax.jacfwd(residual))(jnp.asarray(z0)))
    free = np.concatenate([plan.pose_mask.reshape(-1), plan.intr_mask.reshape(-1),
                           np.ones(3 * st.n_pt)]) > 0
    Jf = J[:, free]
    e = np.asarray(jax.jit(residual)(jnp.asarray(z0)))
    sigma0_sq = e @ e / (len(e) - free.sum())
    N = Jf.T @ Jf
    d = 1.0 / np.sqrt(np.diag(N))  # Jacobi-scaled inverse: px, m and rad columns differ by 1e6
    Ns = d[:, None] * N * d[None, :]
    C = sigma0_sq * d[:, None] * np.linalg.inv(Ns) * d[None, :]
    full = np.zeros((free.size, free.size))
    full[np.ix_(free, free)] = C
    sel, labels = r._free_camera_columns()  # free blocks (held components: zero rows)
    C_cam = full[np.ix_(sel, sel)]
    assert labels[0] == "sensor1.wx" and any(lab.startswith("frame") for lab in labels)
    np.testing.assert_allclose(cc["cov"], C_cam, rtol=1e-6, atol=1e-9 * np.max(np.abs(C_cam)))


@pytest.mark.parametrize("direct", [True, False])
@pytest.mark.parametrize("rigs", [True, False])
def test_dense_reduced_camera_matrix_equals_the_entrywise_scatter(noisy, rigs, direct,
                                                                  monkeypatch):
    """as_matrix()'s sub-block assembly (pose-pose, pose-intrinsic, intrinsic-intrinsic
    windows, the intrinsic-pose part by symmetry) equals one scalar scatter per entry, for
    the rig layout (overlapping frame and sensor columns) and independent images, with a
    camera-side prior term (position priors: arbitrary columns); the track pairs summed per
    image pair first, or scattered straight into S's blocks (`linear.direct_pairs`)."""
    from jaxcal.ba import _kernels as K
    from jaxcal.ba import linear, normal
    from jaxcal.ba.adjustment import problem_data
    from jaxcal.ba.data import initial_unknowns
    from jaxcal.ba.plan import analyze

    _, rec, _ = noisy
    p = read_colmap(rec, rigs=rigs)
    C = -np.einsum("nji,nj->ni", _matrices(p.quat_wxyz), p.translation)
    p = p.replace(position_prior_xyz=C, position_prior_sigma=np.full(C.shape, 0.05))
    plan = analyze(p, ba.Refine(), ba.Gauge.controlled(), OPTS)
    st = plan.structure
    data = problem_data(plan, p)
    monkeypatch.setattr(linear, "direct_pairs", lambda st: direct)

    @jax.jit
    def both(data):
        b = normal.normal_blocks(st, initial_unknowns(st, data), data, data.pose_mask)
        lam = jnp.asarray(1e-2)
        Vinv = K.inv3(b.V + lam * jax.vmap(jnp.diag)(b.Dp))
        op = linear.ReducedCameraSystem(blocks=b, Vinv=Vinv, lam=lam, data=data, st=st)
        return op.as_matrix(), op._as_matrix_scalar()

    A, B = (np.asarray(a) for a in both(data))
    assert len(data.priors) == 1 and np.allclose(A, A.T, rtol=0, atol=1e-9 * np.abs(A).max())
    np.testing.assert_allclose(A, B, rtol=1e-12, atol=1e-12 * np.abs(B).max())


def test_lm_state_struct_of_a_rig_equals_the_traced_normal_blocks(noisy):
    """normal_blocks_struct on a rig (per view: sensor and frame pose blocks) has the shapes
    and dtypes jax.eval_shape traces for normal_blocks (tests/ba/test_normal_struct.py: the
    single-camera problems)."""
    import equinox as eqx

    from jaxcal.ba.adjustment import problem_data
    from jaxcal.ba.data import initial_unknowns
    from jaxcal.ba.normal import normal_blocks, normal_blocks_struct
    from jaxcal.ba.plan import analyze

    p = noisy[2]
    plan = analyze(p, ba.Refine(intrinsics="all"), _gauge(p), OPTS)
    data = problem_data(plan, p)
    y = initial_unknowns(plan.structure, data)
    assert plan.structure.view_blocks == 2
    want = eqx.filter_eval_shape(normal_blocks, plan.structure, y, data, data.pose_mask)
    got = normal_blocks_struct(plan.structure, y, data, data.pose_mask)
    assert jax.tree_util.tree_structure(got) == jax.tree_util.tree_structure(want)
    assert [(a.shape, a.dtype) for a in jax.tree_util.tree_leaves(got)] == \
        [(b.shape, b.dtype) for b in jax.tree_util.tree_leaves(want)]
