"""Conversions between camera parameterisations: COLMAP models <-> OpenCV <-> Metashape frame.

`convert(src, params, dst, width=, height=, src_origin=, dst_origin=)` returns the parameters
of model `dst` that best reproduce model `src` over the image, with

* exact formulas where `dst` contains `src` (SIMPLE_PINHOLE -> ... -> OPENCV -> FULL_OPENCV ->
  OPENCV_FULL14, SIMPLE_RADIAL_FISHEYE -> RADIAL_FISHEYE -> OPENCV_FISHEYE, OPENCV <->
  METASHAPE_FRAME when Metashape's b2, k3, k4 are zero: f = fy, b1 = fx - fy, cx = cx - w/2,
  p1_metashape = p2_opencv, p2_metashape = p1_opencv);
* otherwise a least-squares refit on a dense grid of the image: the source model's rays of an
  n x n pixel grid (corners included) are projected by `dst`, and Levenberg-Marquardt
  (optimistix) minimises the pixel differences.

Either way the result reports ``max_error_px``, the largest pixel discrepancy between the two
models over the grid (~1e-12 for exact conversions), so a caller can decide whether a refit is
good enough.

Pixel origin: ``"colmap"`` and ``"metashape"`` put the centre of the top-left pixel at
(0.5, 0.5), ``"opencv"`` at (0, 0); the same physical pixel has coordinates 0.5 px larger in
COLMAP's convention. Parameters are shifted accordingly (`shift_pixel_origin`).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ._project import cam_ray_from_img, img_from_cam, shift_pixel_origin
from ._registry import get_model

PIXEL_ORIGIN = {"opencv": 0.0, "colmap": 0.5, "metashape": 0.5}
"""Coordinate of the centre of the top-left pixel in each convention."""

# Nested models: each embeds exactly into the ones listed (remaining parameters zero).
_CHAINS = (
    ("SIMPLE_PINHOLE", "PINHOLE", "OPENCV", "FULL_OPENCV", "OPENCV_FULL14"),
    ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"),
    ("SIMPLE_FISHEYE", "FISHEYE", "OPENCV_FISHEYE"),
    ("SIMPLE_FISHEYE", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "OPENCV_FISHEYE"),
    ("SIMPLE_DIVISION", "DIVISION"),
)
_ALIASES = {"fx": ("fx", "f"), "fy": ("fy", "f"), "k1": ("k1", "k")}


@dataclasses.dataclass(frozen=True)
class ConversionResult:
    """Parameters of the target model plus how well they reproduce the source."""

    model: str
    params: np.ndarray
    max_error_px: float
    """Largest pixel discrepancy between source and converted model over the grid."""
    exact: bool
    """True when a closed-form mapping was used (no refit)."""


def _origin(name: str) -> float:
    try:
        return PIXEL_ORIGIN[name]
    except KeyError:
        raise ValueError(f"pixel origin {name!r} unknown; use one of {sorted(PIXEL_ORIGIN)}.") from None


def _embeds(src: str, dst: str) -> bool:
    """Whether `dst` contains `src` exactly (transitively along _CHAINS)."""
    seen, todo = {src}, [src]
    while todo:
        a = todo.pop()
        for c in _CHAINS:
            if a in c[:-1]:
                b = c[c.index(a) + 1]
                if b not in seen:
                    seen.add(b)
                    todo.append(b)
    return dst in seen


def _by_name(src: str, params: np.ndarray, dst: str) -> np.ndarray:
    ms, md = get_model(src), get_model(dst)
    out = np.zeros(md.num_params)
    for j, name in enumerate(md.param_names):
        for cand in _ALIASES.get(name, (name,)):
            if cand in ms.param_names:
                out[j] = params[ms.index(cand)]
                break
    return out


def _exact(src: str, p: np.ndarray, dst: str, width: float, height: float) -> np.ndarray | None:
    """Closed-form parameters of `dst` equal to `src` (same pixel origin), or None."""
    if src == dst:
        return p.copy()
    if _embeds(src, dst):
        return _by_name(src, p, dst)
    ms = get_model(src)
    if dst == "METASHAPE_FRAME" and _embeds(src, "OPENCV"):
        o = _by_name(src, p, "OPENCV")
        fx, fy, cx, cy, k1, k2, p1, p2 = o
        return np.array([fy, cx - width / 2, cy - height / 2, fx - fy, 0.0, k1, k2, 0.0, 0.0,
                         p2, p1, float(width), float(height)])
    if dst == "METASHAPE_FRAME" and src in ("FULL_OPENCV", "OPENCV_FULL14"):
        extra = p[ms.index("k4"):]
        if np.all(extra == 0):
            fx, fy, cx, cy, k1, k2, p1, p2, k3 = p[:9]
            return np.array([fy, cx - width / 2, cy - height / 2, fx - fy, 0.0, k1, k2, k3, 0.0,
                             p2, p1, float(width), float(height)])
        return None
    if src == "METASHAPE_FRAME":
        f, cx, cy, b1, b2, k1, k2, k3, k4, P1, P2, w, h = p
        if b2 != 0 or k4 != 0:
            return None
        full = np.array([f + b1, f, w / 2 + cx, h / 2 + cy, k1, k2, P2, P1, k3, 0, 0, 0])
        if dst in ("FULL_OPENCV", "OPENCV_FULL14"):
            return _by_name("FULL_OPENCV", full, dst)
        if dst == "OPENCV" and k3 == 0:
            return full[:8]
    return None


def _grid(model, params, width, height, n):
    u, v = np.meshgrid(np.linspace(0, width, n), np.linspace(0, height, n))
    pix = np.stack([u.ravel(), v.ravel()], -1)
    if model.name == "BAL":
        pix = pix - np.array([width / 2, height / 2])
    rays, valid = cam_ray_from_img(model, params, pix)
    return pix, np.asarray(rays), np.asarray(valid)


def _refit(dst: str, x0: np.ndarray, rays, target, fixed_mask, max_steps: int):
    import optimistix as optx

    model = get_model(dst)
    x0 = jnp.asarray(x0)
    free = ~np.asarray(fixed_mask)
    scale = np.where(np.abs(np.asarray(x0)) > 1, np.abs(np.asarray(x0)), 1.0)[free]

    def residual(z, _):
        p = x0.at[free].set(z * scale)
        uv, _ = img_from_cam(model, p, rays)
        return (uv - target).ravel()

    sol = optx.least_squares(residual, optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12),
                             x0[free] / scale, max_steps=max_steps, throw=False)
    return np.asarray(x0.at[free].set(sol.value * scale))


def convert(
    src: str,
    params,
    dst: str,
    *,
    width: float,
    height: float,
    src_origin: str = "colmap",
    dst_origin: str = "colmap",
    grid: int = 41,
    max_steps: int = 200,
) -> ConversionResult:
    """Parameters of camera model `dst` reproducing model `src` on a `width` x `height` image.

    Args:
        src, dst: registered model names; params: `src`'s parameters (its order).
        src_origin, dst_origin: pixel convention of the input and the returned parameters
            ("colmap"/"metashape": top-left pixel centre at (0.5, 0.5); "opencv": at (0, 0)).
        grid: the grid is grid x grid pixels over [0, width] x [0, height].

    Returns:
        ConversionResult(model, params, max_error_px, exact). Exact where `dst` contains `src`
        (see the module docstring), least-squares refit otherwise.

    Raises:
        ValueError: unknown names, wrong parameter count, grid pixels outside `src`'s domain.
    """
    ms, md = get_model(src), get_model(dst)
    p = np.asarray(params, dtype=np.float64)
    ms.check_params(p)
    shift = _origin(dst_origin) - _origin(src_origin)
    pix, rays, valid = _grid(ms, p, width, height, grid)
    if not valid.all():
        raise ValueError(f"convert({src!r} -> {dst!r}): {int((~valid).sum())} of {valid.size} grid "
                         f"pixels have no ray in {src}; check the parameters and image size.")
    target = pix + shift
    exact = _exact(src, p, dst, width, height)
    if exact is not None:
        out = shift_pixel_origin(dst, exact, shift) if shift else exact
        is_exact = True
    else:
        x0 = _from_named(md, _named(ms, p), width, height)
        x0 = shift_pixel_origin(dst, x0, shift)
        fixed = np.array([n in md.metadata_names for n in md.param_names])
        out = _refit(dst, x0, rays, target, fixed, max_steps)
        is_exact = False
    uv, ok = img_from_cam(md, out, rays)
    err = np.abs(np.asarray(uv) - target)
    err = np.where(np.asarray(ok)[:, None], err, np.inf)
    return ConversionResult(dst, np.asarray(out), float(err.max()), is_exact)


def _named(model, p) -> dict:
    """Parameters by OpenCV-style name (fx, fy, cx, cy absolute, k1.., p1, p2 OpenCV's)."""
    if model.name == "METASHAPE_FRAME":
        f, cx, cy, b1, b2, k1, k2, k3, k4, P1, P2, w, h = p
        return {"fx": f + b1, "fy": f, "cx": w / 2 + cx, "cy": h / 2 + cy, "k1": k1, "k2": k2,
                "k3": k3, "p1": P2, "p2": P1}
    d = {n: float(v) for n, v in zip(model.param_names, p)}
    if "f" in d:
        d.setdefault("fx", d["f"])
        d.setdefault("fy", d["f"])
    if "k" in d:
        d.setdefault("k1", d["k"])
    return d


def _from_named(model, d: dict, width, height) -> np.ndarray:
    """Start values for `model` from `_named` values (missing distortion 0), for a refit."""
    fx = d.get("fx", d.get("f", width / 2))
    fy = d.get("fy", fx)
    if model.name == "METASHAPE_FRAME":
        g = lambda n: d.get(n, 0.0)  # noqa: E731
        return np.array([fy, d.get("cx", width / 2) - width / 2, d.get("cy", height / 2) - height / 2,
                         fx - fy, 0.0, g("k1"), g("k2"), g("k3"), 0.0, g("p2"), g("p1"),
                         float(width), float(height)])
    full = dict(d, f=0.5 * (fx + fy), fx=fx, fy=fy, k=d.get("k1", 0.0))
    full.setdefault("cx", width / 2)
    full.setdefault("cy", height / 2)
    out = np.array([full.get(n, 0.0) for n in model.param_names])
    for n, v in zip(model.metadata_names, (width, height)):
        out[model.index(n)] = v
    return out


def opencv_to_metashape(fx, fy, cx, cy, k1, k2, p1, p2, k3=0.0, *, width, height):
    """Metashape frame params from OpenCV's K and distCoeffs (exact, OpenCV pixel origin in):
    f = fy, b1 = fx - fy, cx = cx + 0.5 - width / 2 (same for cy), P1 = p2, P2 = p1."""
    return np.array([fy, cx + 0.5 - width / 2, cy + 0.5 - height / 2, fx - fy, 0.0, k1, k2, k3,
                     0.0, p2, p1, float(width), float(height)])


def metashape_to_opencv(params):
    """(K (3, 3), distCoeffs (k1, k2, p1, p2, k3)) in OpenCV's pixel origin from Metashape frame
    params; exact when b2 = k4 = 0 (ValueError otherwise: use `convert` to refit)."""
    f, cx, cy, b1, b2, k1, k2, k3, k4, P1, P2, w, h = np.asarray(params, dtype=np.float64)
    if b2 != 0 or k4 != 0:
        raise ValueError("metashape_to_opencv: b2 (skew) and k4 have no OpenCV equivalent; use "
                         "jaxcal.camera.conversions.convert(..., 'OPENCV_FULL14', ...) to refit.")
    K = np.array([[f + b1, 0, w / 2 + cx - 0.5], [0, f, h / 2 + cy - 0.5], [0, 0, 1.0]])
    return K, np.array([k1, k2, P2, P1, k3])


