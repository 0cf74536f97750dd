"""OpenCV-family perspective models (COLMAP OPENCV, FULL_OPENCV). Parameter order is COLMAP's;
mapping to OpenCV's distCoeffs order lives in jaxcal/io/opencv.py."""

import jax.numpy as jnp

from ._project import perspective_model
from ._registry import register_model


def _opencv(extra, xy):
    """Radial (k1, k2) and decentering (p1, p2) distortion, OpenCV/COLMAP convention:
    x_d = x (1 + k1 r^2 + k2 r^4) + 2 p1 x y + p2 (r^2 + 2 x^2), y_d likewise with p1 <-> p2."""
    k1, k2, p1, p2 = extra
    x, y = xy
    r2 = x * x + y * y
    radial = k1 * r2 + k2 * r2 * r2
    return xy + jnp.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                           y * radial + 2 * p2 * x * y + p1 * (r2 + 2 * y * y)])


def _full_opencv(extra, xy):
    """Rational radial (k1..k6), decentering (p1, p2): x_d = x (1+k1 r^2+k2 r^4+k3 r^6) /
    (1+k4 r^2+k5 r^4+k6 r^6) + tangential."""
    k1, k2, p1, p2, k3, k4, k5, k6 = extra
    x, y = xy
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
    return jnp.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                      y * radial + 2 * p2 * x * y + p1 * (r2 + 2 * y * y)])


OPENCV = register_model(
    perspective_model("OPENCV", ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"), _opencv)
)
FULL_OPENCV = register_model(
    perspective_model(
        "FULL_OPENCV",
        ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
        _full_opencv,
    )
)


def tilt_matrix(tau_x, tau_y):
    """OpenCV's tilted-sensor matrix (computeTiltProjectionMatrix): R = R_y(tau_y) R_x(tau_x),
    then the projection back onto the z = 1 plane along R's z axis. (3, 3)."""
    cx, sx = jnp.cos(tau_x), jnp.sin(tau_x)
    cy, sy = jnp.cos(tau_y), jnp.sin(tau_y)
    one, zero = jnp.ones_like(cx), jnp.zeros_like(cx)
    rot_x = jnp.stack([jnp.stack([one, zero, zero]), jnp.stack([zero, cx, sx]),
                       jnp.stack([zero, -sx, cx])])
    rot_y = jnp.stack([jnp.stack([cy, zero, -sy]), jnp.stack([zero, one, zero]),
                       jnp.stack([sy, zero, cy])])
    r = rot_y @ rot_x
    proj_z = jnp.stack([jnp.stack([r[2, 2], zero, -r[0, 2]]), jnp.stack([zero, r[2, 2], -r[1, 2]]),
                        jnp.stack([zero, zero, one])])
    return proj_z @ r


def _opencv_full14(extra, xy):
    """cv2.projectPoints with all 14 distCoeffs (k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4,
    tau_x, tau_y): rational radial, decentering, thin prism, then the tilted-sensor homography.

    x'' = x R + 2 p1 x y + p2 (r^2 + 2 x^2) + s1 r^2 + s2 r^4,
    y'' = y R + p1 (r^2 + 2 y^2) + 2 p2 x y + s3 r^2 + s4 r^4, R = (1+k1 r^2+k2 r^4+k3 r^6) /
    (1+k4 r^2+k5 r^4+k6 r^6); [x''', y''', 1] ~ tilt_matrix(tau_x, tau_y) [x'', y'', 1]."""
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4, tau_x, tau_y = extra
    x, y = xy
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
    t = tilt_matrix(tau_x, tau_y) @ jnp.stack([xd, yd, jnp.ones_like(xd)])
    w = jnp.where(t[2] != 0, t[2], 1.0)  # as OpenCV: invProj = vecTilt(2) ? 1/vecTilt(2) : 1
    return t[:2] / w


OPENCV_FULL14 = register_model(
    perspective_model(
        "OPENCV_FULL14",
        ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6",
         "s1", "s2", "s3", "s4", "tau_x", "tau_y"),
        _opencv_full14,
        source="OpenCV",
        doc="OpenCV's full 14-coefficient pinhole model exactly as cv2.projectPoints computes "
            "it (not a COLMAP model; the first 12 parameters are FULL_OPENCV's). After fx, fy, "
            "cx, cy the parameters are OpenCV's distCoeffs in OpenCV's order; tilt angles in "
            "rad. Pixel origin as the parameters were estimated (OpenCV: top-left pixel centre "
            "at (0, 0)).\n" + (_opencv_full14.__doc__ or ""),
    )
)
