"""A term is its residual: `AbstractTerm.linearize`'s default (jax.jacfwd of the declared row in
the tangent space of its blocks) equals every built-in term's hand-written linearisation, and
a term whose rows the normal equations cannot take is refused when it is built."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.camera import get_model
from jaxcal.ba.data import Frame
from jaxcal.ba.plan import Structure
from jaxcal.ba.terms import (AbstractTerm, Blocks, CameraPositionPrior, IntrinsicPrior,
                             PointPrior, ReprojectionTerm, RigCameraPositionPrior,
                             RigViewReprojection, TermBlocks, intrinsic_cols, pose_cols)
from jaxcal.geometry import so3

N_CAM, N_IMG, N_PT, N_OBS = 2, 6, 9, 40
ST = Structure(model="RADIAL", intr_cols=(0, 1, 2, 3, 4), n_cam=N_CAM, n_img=N_IMG, n_pt=N_PT,
               n_obs=N_OBS, n_pairs=0, n_ip=0, merged_blocks=False,
               linear_solver="dense_cholesky")
INTR = np.array([800.0, 320.0, 240.0, -0.08, 0.02])


def _look_at(centre):
    z = -centre / np.linalg.norm(centre)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def _frame(seed=0):
    """Cameras on a ring looking at a cloud of points, rotations away from their start."""
    rng = np.random.default_rng(seed)
    ang = np.linspace(0, 2 * np.pi, N_IMG, endpoint=False)
    C = np.stack([10 * np.cos(ang), 10 * np.sin(ang), 2.0 + np.sin(ang)], 1)
    R = np.stack([_look_at(c) for c in C])
    rot = 0.02 * rng.standard_normal((N_IMG, 3))
    R0 = np.einsum("nij,njk->nik", np.asarray(so3.exp(jnp.asarray(-rot))), R)
    intr = INTR * (1 + 0.01 * rng.standard_normal((N_CAM, 5)))
    a = jnp.asarray
    return Frame(intrinsics=a(intr), R=a(R), t=a(-np.einsum("nij,nj->ni", R, C)),
                 X=a(rng.uniform(-2, 2, (N_PT, 3))), R0=a(R0), rot=a(rot))


def _dense(tb: TermBlocks, n_c=ST.n_c):
    n, r = tb.residual.shape
    J = np.zeros((n, r, n_c + 1))
    if tb.cam_jac is not None:
        cols, cam = np.asarray(tb.cam_cols), np.asarray(tb.cam_jac)
        for j in range(cols.shape[1]):
            np.add.at(J, (np.arange(n), slice(None), cols[:, j]), cam[:, :, j])
    return J


def _assert_default_equals_hand_written(term, st=ST, frame=None):
    frame = _frame() if frame is None else frame
    # jitted: the default's vmap of jacfwd runs op by op (slowly) when eager
    hand = jax.jit(lambda t, f: t.linearize(st, f))(term, frame)
    auto = jax.jit(lambda t, f: AbstractTerm.linearize(t, st, f))(term, frame)
    scale = max(1.0, float(np.max(np.abs(_dense(hand, st.n_c)))))
    np.testing.assert_allclose(auto.residual, hand.residual, rtol=0, atol=1e-10)
    np.testing.assert_allclose(_dense(auto, st.n_c), _dense(hand, st.n_c), rtol=0,
                               atol=1e-10 * scale)
    assert (auto.pt_jac is None) == (hand.pt_jac is None)
    if hand.pt_jac is not None:
        np.testing.assert_allclose(auto.pt_jac, hand.pt_jac, rtol=0, atol=1e-10 * scale)
        np.testing.assert_array_equal(auto.pt_idx, hand.pt_idx)
        np.testing.assert_array_equal(auto.pt_support, hand.pt_support)
    np.testing.assert_allclose(jax.jit(lambda t, f: AbstractTerm.residual(t, st, f))(term, frame),
                               jax.jit(lambda t, f: t.residual(st, f))(term, frame), rtol=0,
                               atol=1e-10)


def _observations(seed=1, n=N_OBS, n_img=N_IMG):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, n_img, n).astype(np.int32)
    grp = (img % N_CAM).astype(np.int32)
    weight = rng.uniform(0.5, 2.0, n)
    weight[3] = 0.0
    return rng, img, grp, weight


def _pixels(rng, fr, img, pt, grp, R=None, t=None):
    """Projections of the points with noise, a fifth of them 30 px off (the losses bend)."""
    model = get_model(ST.model)
    R = np.asarray(fr.R)[img] if R is None else R
    t = np.asarray(fr.t)[img] if t is None else t
    pc = np.einsum("nij,nj->ni", R, np.asarray(fr.X)[pt]) + t
    uv = np.asarray(jax.vmap(lambda th, p: model.project(th, p)[0])(fr.intrinsics[grp], pc))
    off = np.where(rng.uniform(size=(len(img), 1)) < 0.2, 30.0, 0.0)
    return jnp.asarray(uv + rng.normal(0, 1.0, uv.shape) + off)


def _reprojection(rng, loss, pixels, img, pt, grp, weight, cols, **rig):
    robust = None if loss == "trivial" else jnp.asarray((rng.uniform(size=len(img)) < 0.8) * 1.0)
    cls = RigViewReprojection if rig else ReprojectionTerm
    a = lambda x: jnp.asarray(x, jnp.int32)  # noqa: E731
    return cls(pixels=pixels, weight=jnp.asarray(weight), obs_img=a(img), obs_pt=a(pt),
               obs_grp=a(grp), obs_cols=a(cols), robust=robust, loss=loss, loss_scale=2.0,
               **{k: a(v) for k, v in rig.items()})


@pytest.mark.parametrize("loss", ["trivial", "cauchy"])
def test_reprojection_linearize_equals_the_autodiff_default(loss):
    rng, img, grp, weight = _observations()
    pt = rng.integers(0, N_PT, N_OBS).astype(np.int32)
    fr = _frame()
    cols = np.concatenate([pose_cols(ST, jnp.asarray(img)), intrinsic_cols(ST, jnp.asarray(grp))], 1)
    term = _reprojection(rng, loss, _pixels(rng, fr, img, pt, grp), img, pt, grp, weight, cols)
    _assert_default_equals_hand_written(term, frame=fr)


def _rig():
    """Two sensors (pose blocks 0, 1: near the rig frame) in four frames (blocks 2..5 on the
    ring): views v = (frame 2 + v // 2, sensor v % 2)."""
    fr = _frame()
    rng = np.random.default_rng(5)
    Rs = np.asarray(so3.exp(jnp.asarray(0.05 * rng.standard_normal((2, 3)))))
    R = np.asarray(fr.R).copy()
    R0 = np.asarray(fr.R0).copy()
    t = np.asarray(fr.t).copy()
    R[:2], t[:2] = Rs, 0.2 * rng.standard_normal((2, 3))
    R0[:2] = np.einsum("nij,njk->nik", np.asarray(so3.exp(-fr.rot[:2])), Rs)
    fr = eqx.tree_at(lambda f: (f.R, f.R0, f.t), fr, (jnp.asarray(R), jnp.asarray(R0),
                                                      jnp.asarray(t)))
    view_frame, view_sensor = 2 + np.arange(8) // 2, np.arange(8) % 2
    st = Structure(model=ST.model, intr_cols=ST.intr_cols, n_cam=N_CAM, n_img=N_IMG, n_pt=N_PT,
                   n_obs=N_OBS, n_pairs=0, n_ip=0, merged_blocks=False,
                   linear_solver="dense_cholesky", n_view=8, view_blocks=2)
    return st, fr, view_frame, view_sensor


@pytest.mark.parametrize("loss", ["trivial", "cauchy"])
def test_rig_reprojection_linearize_equals_the_autodiff_default(loss):
    st, fr, vf, vs = _rig()
    rng, img, grp, weight = _observations(n_img=8)
    pt = rng.integers(0, N_PT, N_OBS).astype(np.int32)
    R, t = np.asarray(fr.R), np.asarray(fr.t)
    Rv = np.einsum("nij,njk->nik", R[vs], R[vf])[img]
    tv = (np.einsum("nij,nj->ni", R[vs], t[vf]) + t[vs])[img]
    cols = np.concatenate([pose_cols(st, jnp.asarray(vf[img])), pose_cols(st, jnp.asarray(vs[img])),
                           intrinsic_cols(st, jnp.asarray(grp))], 1)
    term = _reprojection(rng, loss, _pixels(rng, fr, img, pt, grp, Rv, tv), img, pt, grp, weight,
                         cols, view_frame=vf, view_sensor=vs)
    _assert_default_equals_hand_written(term, st, fr)


def test_rig_camera_position_prior_linearize_equals_the_autodiff_default():
    st, fr, vf, vs = _rig()
    rng = np.random.default_rng(2)
    w = rng.uniform(1.0, 20.0, (8, 3))
    w[1] = 0.0
    term = RigCameraPositionPrior(xyz=jnp.asarray(rng.normal(0, 10, (8, 3))), weight=jnp.asarray(w),
                                  view_frame=jnp.asarray(vf, jnp.int32),
                                  view_sensor=jnp.asarray(vs, jnp.int32))
    _assert_default_equals_hand_written(term, st, fr)


def test_point_prior_linearize_equals_the_autodiff_default():
    rng = np.random.default_rng(3)
    w = rng.uniform(10.0, 100.0, (4, 3))
    w[2, 1] = 0.0
    term = PointPrior(point_idx=jnp.asarray([0, 3, 5, 8], jnp.int32),
                      xyz=jnp.asarray(rng.normal(0, 1, (4, 3))), weight=jnp.asarray(w))
    _assert_default_equals_hand_written(term)


def test_camera_position_prior_linearize_equals_the_autodiff_default():
    rng = np.random.default_rng(4)
    term = CameraPositionPrior(xyz=jnp.asarray(rng.normal(0, 10, (N_IMG, 3))),
                               weight=jnp.asarray(rng.uniform(1.0, 20.0, (N_IMG, 3))))
    _assert_default_equals_hand_written(term)


def test_intrinsic_prior_linearize_equals_the_autodiff_default():
    rng = np.random.default_rng(6)
    L = np.triu(rng.normal(0, 1, (N_CAM, 5, 5)))
    term = IntrinsicPrior(mean=jnp.asarray(INTR * (1 + 0.01 * rng.normal(size=(N_CAM, 5)))),
                          sqrt_info=jnp.asarray(L))
    _assert_default_equals_hand_written(term)


class _PointDistance(AbstractTerm):
    """|X_a - X_b| - d: a scale bar between two points (point-point coupling)."""

    a: jax.Array
    b: jax.Array
    d: jax.Array

    def blocks(self):
        return Blocks(points=(self.a, self.b))

    def row(self, k, v):
        return jnp.linalg.norm(v.point - v.point) - self.d[k]  # never reached

    def num_conditions(self):
        return jnp.asarray(float(self.a.shape[0]))


class _CentreToPoint(AbstractTerm):
    """|C_i - X_p| - d: a row over a pose and a point (camera-point coupling)."""

    img: jax.Array
    pt: jax.Array
    d: jax.Array

    def blocks(self):
        return Blocks(poses=(self.img,), points=(self.pt,))

    def row(self, k, v):
        return jnp.linalg.norm(v.poses[0].centre - v.point) - self.d[k]

    def num_conditions(self):
        return jnp.asarray(float(self.img.shape[0]))


class _HandWrittenCentreToPoint(_CentreToPoint):
    """The same rows with a hand-written linearize and no declared blocks: refused when the
    solve is built (its cross block would otherwise be dropped)."""

    def blocks(self):
        return None

    def _one(self, w, t, r0, x, d):
        return (jnp.linalg.norm(-(so3.exp(w) @ r0).T @ t - x) - d)[None]

    def _args(self, fr):
        i = self.img
        return fr.rot[i], fr.t[i], fr.R0[i], fr.X[self.pt], self.d

    def residual(self, st, frame):
        return jax.vmap(self._one)(*self._args(frame))

    def linearize(self, st, frame):
        args = self._args(frame)
        Jw, Jt, Jx = jax.vmap(jax.jacfwd(self._one, argnums=(0, 1, 3)))(*args)
        return TermBlocks(residual=self.residual(st, frame),
                          cam_jac=jnp.concatenate([Jw, Jt], 2), cam_cols=pose_cols(st, self.img),
                          pt_jac=Jx, pt_idx=self.pt, pt_support=jnp.zeros(self.pt.shape))


def test_terms_over_two_points_or_a_pose_and_a_point_keep_their_points():
    """Point-point and camera-point rows are taken: the plan keeps their points on the camera
    side (host-side analysis only; tests/ba/test_kept_points.py solves with them)."""
    import jaxcal.ba as ba
    from jaxcal.ba.terms import keeps_points
    from tests.ba.synth import make_block

    _, start = make_block(seed=1, n_img=4, n_pt=20, n_gcp=4)
    one = jnp.array([0], jnp.int32)
    for term, kept in ((_PointDistance(a=one, b=one + 3, d=jnp.array([1.0])), (0, 3)),
                       (_CentreToPoint(img=one, pt=one + 5, d=jnp.array([1.0])), (5,))):
        assert keeps_points(term)
        plan = ba.analyze(start, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions(),
                          extra_terms=(term,))
        assert plan.structure.kept_points == kept
        assert plan.structure.n_c == plan.structure.kept_col0 + 3 * len(kept)


def test_blocks_of_unequal_lengths_are_refused_when_built():
    with pytest.raises(ValueError, match="one integer index array"):
        _PointDistance(a=jnp.array([0, 1], jnp.int32), b=jnp.array([2], jnp.int32),
                       d=jnp.array([1.0]))


def test_a_hand_written_camera_point_term_is_refused_when_the_solve_is_built():
    import jaxcal.ba as ba
    from tests.ba.synth import make_block

    _, start = make_block(seed=1, n_img=4, n_pt=20, n_gcp=4)
    one = jnp.array([0], jnp.int32)
    term = _HandWrittenCentreToPoint(img=one, pt=one, d=jnp.array([10.0]))
    with pytest.raises(ValueError, match="_HandWrittenCentreToPoint.linearize gives rows over "
                       "camera-side and point unknowns"):
        ba.solve(start, gauge=ba.Gauge.controlled(), terms=(term,),
                 options=ba.SolveOptions(covariance=False))
