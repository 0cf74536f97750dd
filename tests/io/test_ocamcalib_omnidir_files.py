"""OCamCalib's calib_results.txt and cv2.omnidir's YAML: jaxcal writes them for OCAM and MEI
calibrations and reads calib_results.txt back exactly; the written inverse polynomial
(world2cam_fast) reproduces OCAM's exact projection; the YAML reads back through
cv2.FileStorage with OpenCV's pixel origin."""

from __future__ import annotations

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.camera import img_from_cam
from jaxcal.io.ocamcalib import ocamcalib_text, read_ocamcalib
from jaxcal.io.exports import opencv_yaml_text_from_params
from jaxcal.io._errors import FormatError

# a 190-degree lens on a 1280 x 960 sensor (equidistant-like w(r), small affine)
OCAM = np.array([330.0, 641.3, 478.9, -0.3582, 0.0570, -0.0556, 1.0004, -0.0003, 0.0])


def test_calib_results_round_trip_and_the_inverse_polynomial(tmp_path):
    p = tmp_path / "calib_results.txt"
    p.write_text(ocamcalib_text(OCAM, 1280, 960))
    got = read_ocamcalib(p)
    np.testing.assert_allclose(got["params"], OCAM, rtol=1e-14, atol=1e-12)
    assert (got["width"], got["height"]) == (1280, 960)
    # world2cam_fast as the toolbox's C code does it, against jaxcal's exact projection
    rng = np.random.default_rng(0)
    th = rng.uniform(0, np.deg2rad(90), 200)
    ph = rng.uniform(0, 2 * np.pi, 200)
    rays = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], 1)
    uv, ok = jax.jit(img_from_cam, static_argnums=0)("OCAM", jnp.asarray(OCAM), jnp.asarray(rays))
    uv = np.asarray(uv)[np.asarray(ok)]
    rays = rays[np.asarray(ok)]
    # toolbox frame: (x, y, z) = (y_jaxcal, x_jaxcal, -z_jaxcal); rho = invpol(atan(z / norm))
    X, Y, Z = rays[:, 1], rays[:, 0], -rays[:, 2]
    t = np.arctan(Z / np.hypot(X, Y))
    rho = np.polynomial.polynomial.polyval(t, got["invpol"])
    x, y = X / np.hypot(X, Y) * rho, Y / np.hypot(X, Y) * rho
    c, d, e = OCAM[6:]
    row = x * c + y * d + 478.9  # xc (row), zero-based in the file
    col = x * e + y + 641.3
    err = np.hypot(row - uv[:, 1], col - uv[:, 0])
    assert err.max() < 0.05, err.max()


def test_calib_results_bad_lines(tmp_path):
    p = tmp_path / "c.txt"
    good = ocamcalib_text(OCAM, 1280, 960).splitlines()
    data = [i for i, ln in enumerate(good) if ln.strip() and not ln.startswith("#")]
    bad = list(good)
    bad[data[0]] = "6 " + bad[data[0]].split(" ", 1)[1]
    p.write_text("\n".join(bad))
    with pytest.raises(FormatError, match=rf"c.txt:{data[0] + 1}: the count 6 does not match"):
        read_ocamcalib(p)
    bad = list(good)
    bad[data[3]] = "1.0 zero 0.0"
    p.write_text("\n".join(bad))
    with pytest.raises(FormatError, match="expected numbers .affine"):
        read_ocamcalib(p)
    p.write_text("# nothing\n")
    with pytest.raises(FormatError, match="expected 5 data lines"):
        read_ocamcalib(p)


def test_mei_writes_cv2_omnidir_yaml():
    mei = np.array([1.35, 760.0, 758.0, 639.2, 481.7, -0.21, 0.05, 0.0012, -0.0007])
    text = opencv_yaml_text_from_params("MEI", 1280, 960, mei, pixel_origin="opencv", rms_px=0.31)
    fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    K, D, xi = (fs.getNode(k).mat() for k in ("camera_matrix", "distortion_coefficients", "xi"))
    assert fs.getNode("model").string() == "omnidir"
    np.testing.assert_allclose(K, [[760.0, 0, 639.2], [0, 758.0, 481.7], [0, 0, 1]], rtol=1e-15)
    np.testing.assert_allclose(D.ravel(), mei[5:], rtol=1e-15)
    assert float(xi.ravel()[0]) == 1.35 and fs.getNode("avg_reprojection_error").real() == 0.31
