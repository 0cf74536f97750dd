"""Tiny synthetic blocks with known truth for the BA tests (numpy only, deterministic)."""

from __future__ import annotations

import numpy as np

from jaxcal.ba import BundleProblem


def _look_at(center, target, up=np.array([0.0, 0.0, 1.0])):
    z = target - center
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])  # rows: camera axes in world -> R cam_from_world


def _quat_from_R(R):
    from scipy.spatial.transform import Rotation
    q = Rotation.from_matrix(R).as_quat()  # x y z w
    q = np.concatenate([q[..., 3:], q[..., :3]], -1)
    return np.where(q[..., :1] < 0, -q, q)


def make_block(seed=0, n_img=8, n_pt=120, noise_px=0.5, model="RADIAL", intrinsics=None,
               n_gcp=0, gcp_sigma=0.01, n_check=0, perturb=True):
    """A ring of `n_img` cameras 10 m from a 4 m cloud of points; returns (truth, noisy start).

    The start has intrinsics/poses/points perturbed; the observations carry `noise_px` noise.
    """
    rng = np.random.default_rng(seed)
    if intrinsics is None:
        intrinsics = {"RADIAL": [800.0, 320.0, 240.0, -0.08, 0.02],
                      "SIMPLE_RADIAL": [800.0, 320.0, 240.0, -0.05],
                      "OPENCV": [800.0, 805.0, 320.0, 240.0, -0.08, 0.02, 0.001, -0.001],
                      "BAL": [800.0, -0.08, 0.02]}[model]
    intr = np.asarray(intrinsics, float)[None]
    ang = np.linspace(0, 2 * np.pi, n_img, endpoint=False)
    centers = np.stack([10 * np.cos(ang), 10 * np.sin(ang), 3.0 + np.sin(3 * ang)], 1)
    Rs = np.stack([_look_at(c, np.zeros(3)) for c in centers])
    if model == "BAL":  # BAL looks down -z: flip z and y axes
        Rs = Rs * np.array([1.0, -1.0, -1.0])[None, :, None]
    ts = -np.einsum("nij,nj->ni", Rs, centers)
    pts = rng.uniform(-2, 2, size=(n_pt + n_check, 3))
    # observe every point in every image (small ring: all in view)
    img, pt = np.meshgrid(np.arange(n_img), np.arange(n_pt + n_check), indexing="ij")
    img, pt = img.ravel(), pt.ravel()
    import jax.numpy as jnp
    from jaxcal.camera import img_from_cam
    pc = np.einsum("nij,nj->ni", Rs[img], pts[pt]) + ts[img]
    import jax
    uv, valid = jax.jit(img_from_cam, static_argnums=0)(model, jnp.asarray(intr[0]), jnp.asarray(pc))
    uv = np.asarray(uv)
    assert np.all(np.asarray(valid))
    obs = uv + noise_px * rng.standard_normal(uv.shape)
    is_chk = pt >= n_pt
    q = _quat_from_R(Rs)
    truth = BundleProblem(model=model, intrinsics=intr.copy(), image_camera=np.zeros(n_img, int),
                          quat_wxyz=q, translation=ts, points=pts[:n_pt],
                          obs_pixels=obs[~is_chk], obs_image=img[~is_chk], obs_point=pt[~is_chk],
                          obs_sigma_px=np.full((~is_chk).sum(), noise_px if noise_px > 0 else 1.0))
    extra = {}
    if n_gcp:
        g = rng.choice(n_pt, n_gcp, replace=False)
        extra.update(gcp_point=g, gcp_xyz=pts[g] + gcp_sigma * rng.standard_normal((n_gcp, 3)),
                     gcp_sigma=np.full((n_gcp, 3), gcp_sigma))
    if n_check:
        extra.update(check_xyz=pts[n_pt:], check_obs_pixels=obs[is_chk],
                     check_obs_image=img[is_chk], check_obs_point=pt[is_chk] - n_pt)
    truth = truth.replace(**extra)
    if not perturb:
        return truth, truth
    from scipy.spatial.transform import Rotation
    dR = Rotation.from_rotvec(0.01 * rng.standard_normal((n_img, 3))).as_matrix()
    q0 = _quat_from_R(dR @ Rs)
    intr0 = intr.copy()
    intr0[0, 0] *= 1.03
    if model != "BAL":
        intr0[0, 1:3] += 5.0
    start = truth.replace(intrinsics=intr0, quat_wxyz=q0,
                          translation=ts + 0.05 * rng.standard_normal(ts.shape),
                          points=pts[:n_pt] + 0.05 * rng.standard_normal((n_pt, 3)))
    # distortion starts at zero
    model_o = __import__("jaxcal.camera", fromlist=["get_model"]).get_model(model)
    for n in model_o.extra_names:
        start.intrinsics[0, model_o.index(n)] = 0.0
    return truth, start


def shuffled_collection():
    """An unordered collection (a BundleProblem): benchmarks/synthetic_bal.py's 30-camera
    sequence with its cameras shuffled, so no 1-D order of the images has a narrow band."""
    from benchmarks.bal import ARRAY_KEYS
    from benchmarks.synthetic_bal import make_synthetic_bal
    from jaxcal.io.bal import problem_from_bal_arrays

    a = make_synthetic_bal(30, 600, 1800, seed=3)
    perm = np.random.default_rng(0).permutation(len(a["cameras"]))
    inv = np.argsort(perm)
    a = dict(a, cameras=a["cameras"][perm], camera_index=inv[a["camera_index"]])
    return problem_from_bal_arrays(*(a[k] for k in ARRAY_KEYS))


def random_block_spd(seed, sizes, density):
    """A random SPD matrix (n, n) of supervariable blocks `sizes`, each pair of blocks
    coupled with probability `density` (the host sparse factorisation's test matrices)."""
    rng = np.random.default_rng(seed)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    n = int(starts[-1])
    B = np.zeros((n, n))
    for i in range(len(sizes)):
        for j in range(i, len(sizes)):
            if i == j or rng.random() < density:
                blk = rng.normal(size=(sizes[i], sizes[j]))
                B[starts[i]:starts[i + 1], starts[j]:starts[j + 1]] = blk
                B[starts[j]:starts[j + 1], starts[i]:starts[i + 1]] = blk.T
    return B @ B.T + 0.1 * n * np.eye(n), rng
