"""Multi-view triangulation against simulation truth (exact data and noisy data)."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jaxcal.camera import img_from_cam
from jaxcal.geometry.triangulate import triangulate, triangulate_rays


def _setup(model, params, n_img=5, n_pt=20, seed=0, flip=False):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n_pt, 3))
    C = np.stack([[6 * np.cos(a), 6 * np.sin(a), 2.0] for a in np.linspace(0, 1.5, n_img)])
    Rs = []
    for c in C:
        z = -c / np.linalg.norm(c)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        Rs.append(R * np.array([1, -1, -1.0])[:, None] if flip else R)
    Rs = np.stack(Rs)
    t = -np.einsum("nij,nj->ni", Rs, C)
    img, pt = (a.ravel() for a in np.meshgrid(np.arange(n_img), np.arange(n_pt), indexing="ij"))
    pc = np.einsum("nij,nj->ni", Rs[img], X[pt]) + t[img]
    uv, valid = img_from_cam(model, jnp.asarray(params), jnp.asarray(pc))
    assert np.all(np.asarray(valid))
    q = Rotation.from_matrix(Rs).as_quat()[:, [3, 0, 1, 2]]
    return X, q[img], t[img], np.asarray(uv), img, pt, C


@pytest.mark.parametrize("model,params,flip", [
    ("RADIAL", [700.0, 320.0, 240.0, -0.1, 0.02], False),
    ("BAL", [700.0, -0.1, 0.02], True),   # BAL looks down -z
])
def test_triangulate_recovers_exact_points(model, params, flip):
    X, q, t, uv, img, pt, _ = _setup(model, params, flip=flip)
    P = np.broadcast_to(np.asarray(params), (len(uv), len(params)))
    out = triangulate(model, jnp.asarray(P), jnp.asarray(q), jnp.asarray(t), jnp.asarray(uv),
                      jnp.asarray(pt), len(X))
    np.testing.assert_allclose(out["points"], X, atol=1e-8)
    assert np.all(out["valid"]) and np.all(out["num_views"] == 5)
    assert np.all(out["rms_px"] < 1e-6)


def test_refined_triangulation_beats_linear_on_noisy_pixels():
    model, params = "RADIAL", [700.0, 320.0, 240.0, -0.1, 0.02]
    X, q, t, uv, img, pt, C = _setup(model, params, n_pt=200, seed=3)
    rng = np.random.default_rng(1)
    uvn = uv + rng.standard_normal(uv.shape)
    P = jnp.asarray(np.broadcast_to(np.asarray(params), (len(uv), 5)))
    ref = triangulate(model, P, jnp.asarray(q), jnp.asarray(t), jnp.asarray(uvn), jnp.asarray(pt),
                      len(X), iterations=10)
    lin = triangulate(model, P, jnp.asarray(q), jnp.asarray(t), jnp.asarray(uvn), jnp.asarray(pt),
                      len(X), iterations=0)
    e_ref = np.asarray(ref["rms_px"])
    e_lin = np.asarray(lin["rms_px"])
    assert np.all(e_ref <= e_lin + 1e-9)
    assert np.mean(e_ref) < np.mean(e_lin)


def test_triangulate_rays_intersects_two_skew_rays_at_their_midpoint():
    c = jnp.array([[0.0, 0, 0], [0.0, 1, 1]])
    d = jnp.array([[1.0, 0, 0], [0.0, 0, 1]])
    # ray 1: (s, 0, 0); ray 2: (0, 1, 1 + u): closest points (0,0,0) and (0,1,0)
    X = triangulate_rays(c, d, jnp.array([0, 0]), 1)
    np.testing.assert_allclose(X[0], [0.0, 0.5, 0.0], atol=1e-9)
