"""Simulated lab pre-calibration: a checkerboard session of the UAV camera, calibrated with
jaxcal's own solver, so the pre-calibration error is realistic rather than invented.

The board's corners are known (tie points held fixed, `Refine(points=False)`), which defines
the datum under `Gauge.controlled()`; the poses and the chosen intrinsics are free.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .block import CameraSpec, _normalized, _project, _rodrigues, in_frame


@dataclasses.dataclass(frozen=True)
class CheckerboardSession:
    """A lab session: `num_images` views of a planar board of `cols` x `rows` inner corners
    at `square_m` spacing, from 0.8-1.3 x `distance_m`, tilted up to `max_tilt_deg`, placed
    so that the board reaches every part of the frame; corner noise `sigma_px`."""

    num_images: int = 16
    cols: int = 25
    rows: int = 17
    square_m: float = 0.05
    distance_m: float = 1.1
    max_tilt_deg: float = 30.0
    sigma_px: float = 0.3
    seed: int = 11


@dataclasses.dataclass(frozen=True, eq=False)
class PreCalibration:
    """A calibration: parameter vector (model order), posterior covariance over the refined
    names (order `names`), the full-size covariance (P, P; zero rows for fixed parameters),
    rms_px of the session solve."""

    params: np.ndarray
    names: tuple[str, ...]
    cov: np.ndarray
    cov_full: np.ndarray
    rms_px: float
    num_images: int

    def with_focal_error(self, rel: float, model: str) -> "PreCalibration":
        """The same calibration with every focal length scaled by (1 + rel) (e.g. thermal drift
        of the lens between the lab and the flight)."""
        from ..camera import get_model

        m = get_model(model)
        p = self.params.copy()
        for n in m.focal_names:
            p[m.index(n)] *= 1.0 + rel
        return dataclasses.replace(self, params=p)


def session_problem(camera: CameraSpec, session: CheckerboardSession = CheckerboardSession()):
    """The noisy BundleProblem of a simulated checkerboard session (board in the z = 0 plane)."""
    from ..model import BundleProblem
    from ..camera import get_model

    rng = np.random.default_rng(session.seed)
    params = camera.params()
    gx, gy = np.meshgrid(np.arange(session.cols) * session.square_m,
                         np.arange(session.rows) * session.square_m)
    board = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    board[:, :2] -= board[:, :2].mean(0)
    R_list, t_list = [], []
    # aim points on the board spread over the frame: the board centre lands off-axis
    for i in range(session.num_images):
        d = session.distance_m * rng.uniform(0.8, 1.3)
        tilt = np.deg2rad(session.max_tilt_deg) * rng.uniform(0.2, 1.0)
        az = 2 * np.pi * (i / session.num_images) + rng.uniform(-0.3, 0.3)
        R = _rodrigues([tilt * np.cos(az), tilt * np.sin(az), 0.0])
        R = _rodrigues([0, 0, rng.uniform(-np.pi, np.pi) * 0.2 + (np.pi / 2) * (i % 2)]) @ R
        shift = np.array([0.35 * np.cos(az + 1.0), 0.25 * np.sin(az + 1.0)]) * d
        t = np.array([shift[0], shift[1], d])
        R_list.append(R)
        t_list.append(t)
    R_cw, t_cw = np.array(R_list), np.array(t_list)
    uv, valid, depth = _project(camera.model, params, R_cw, t_cw, board)
    inside = in_frame(camera, uv, valid, depth, _normalized(R_cw, t_cw, board), 5.0)
    ii, pp = np.nonzero(inside)
    from ..geometry import so3_np

    quat = so3_np.quat_from_matrix(R_cw)
    init = params.copy()
    model = get_model(camera.model)
    for n in model.extra_names:
        init[model.index(n)] = 0.0
    return BundleProblem(
        model=camera.model, intrinsics=init[None], image_camera=np.zeros(len(R_cw), np.int64),
        quat_wxyz=quat, translation=t_cw + rng.normal(0, 0.01, t_cw.shape), points=board,
        obs_pixels=uv[ii, pp] + rng.normal(0, session.sigma_px, (len(ii), 2)),
        obs_image=ii.astype(np.int64), obs_point=pp.astype(np.int64),
        obs_sigma_px=np.full(len(ii), session.sigma_px),
        camera_sizes=np.array([[camera.width_px, camera.height_px]]),
        meta={"sim": f"checkerboard session: {len(R_cw)} images, {len(ii)} corners"})


def simulate_precalibration(camera: CameraSpec, refine_names: tuple[str, ...],
                            session: CheckerboardSession = CheckerboardSession()) -> PreCalibration:
    """Calibrate `camera` from a simulated checkerboard session with `jaxcal.ba.solve`."""
    from ..camera import get_model
    from ._solve import solve_problem

    problem = session_problem(camera, session)
    out = solve_problem(problem, refine_names, fix_points=True)
    model = get_model(camera.model)
    P = model.num_params
    full = np.zeros((P, P))
    idx = [model.index(n) for n in out.cov_names]
    full[np.ix_(idx, idx)] = out.intrinsic_cov
    return PreCalibration(params=out.intrinsics, names=tuple(out.cov_names), cov=out.intrinsic_cov,
                          cov_full=full, rms_px=out.rms_px, num_images=problem.num_images)


_CACHE_FILE = "precalibration_cache.json"


def _cache_key(camera: CameraSpec, refine_names, session: CheckerboardSession) -> str:
    import hashlib

    text = repr((camera, tuple(refine_names), session))
    return hashlib.sha1(text.encode()).hexdigest()


def _cache_path():
    from pathlib import Path

    return Path(__file__).resolve().parent.parent / "data" / _CACHE_FILE


def cached_precalibration(camera: CameraSpec, refine_names: tuple[str, ...],
                          session: CheckerboardSession = CheckerboardSession()) -> PreCalibration:
    """`simulate_precalibration`, or its stored result (jaxcal/data/precalibration_cache.json,
    written by `store_precalibration` from the same computation) when camera, refined names
    and session match exactly. Saves the lab session's compile in the demo."""
    import json

    key = _cache_key(camera, refine_names, session)
    path = _cache_path()
    if path.is_file():
        entry = json.loads(path.read_text()).get(key)
        if entry is not None:
            return PreCalibration(params=np.array(entry["params"]), names=tuple(entry["names"]),
                                  cov=np.array(entry["cov"]), cov_full=np.array(entry["cov_full"]),
                                  rms_px=float(entry["rms_px"]), num_images=int(entry["num_images"]))
    return simulate_precalibration(camera, refine_names, session)


def store_precalibration(camera: CameraSpec, refine_names: tuple[str, ...],
                         session: CheckerboardSession = CheckerboardSession()) -> PreCalibration:
    """Compute the pre-calibration and store it in the cache file (maintainers only)."""
    import json

    pc = simulate_precalibration(camera, refine_names, session)
    path = _cache_path()
    data = json.loads(path.read_text()) if path.is_file() else {}
    data[_cache_key(camera, refine_names, session)] = {
        "camera": repr(camera), "session": repr(session), "params": pc.params.tolist(),
        "names": list(pc.names), "cov": pc.cov.tolist(), "cov_full": pc.cov_full.tolist(),
        "rms_px": pc.rms_px, "num_images": pc.num_images}
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(data, indent=1) + "\n")
    return pc
