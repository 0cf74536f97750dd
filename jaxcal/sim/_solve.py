"""The one place where the simulator talks to `jaxcal.ba` (solve, covariance, make_core)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class SolveOutcome:
    """What the experiments need from one adjustment (numpy)."""

    intrinsics: np.ndarray  # (P,) group 0
    quat_wxyz: np.ndarray
    translation: np.ndarray
    points: np.ndarray
    cov_names: tuple[str, ...]  # refined intrinsic names, order of intrinsic_cov
    intrinsic_cov: np.ndarray  # (p, p); empty when nothing refined / covariance off
    rms_px: float
    termination: str
    iterations: int
    sigma0: float
    solve_time_s: float
    point_cov: np.ndarray | None  # (k, 3, 3) for the requested points
    result: object = None


def intrinsic_cov_from_report(report) -> tuple[tuple[str, ...], np.ndarray]:
    """(names, covariance) of intrinsic group 0 from `result.intrinsics_report`."""
    if report is None:
        return (), np.zeros((0, 0))
    if not report:
        return (), np.zeros((0, 0))
    group = report[0]
    names = tuple(group["names"])
    sigma = np.asarray(group["sigma"], float)
    corr = np.asarray(group["correlation"], float)
    return names, corr * np.outer(sigma, sigma)


def make_refine(refine_names, fix_points: bool = False):
    from .. import ba

    names = tuple(refine_names)
    return ba.Refine(intrinsics=names, points=not fix_points)


def default_options(covariance: bool = True, loss: str = "trivial", max_steps: int = 50):
    from .. import ba

    return ba.SolveOptions(loss=loss, covariance=covariance, max_steps=max_steps)


def solve_problem(problem, refine_names, *, fix_points: bool = False, covariance: bool = True,
                  point_cov_idx=None, loss: str = "trivial", max_steps: int = 50) -> SolveOutcome:
    """ba.solve under Gauge.controlled(); posterior covariance of the intrinsics and, when
    `point_cov_idx` is given, of those tie points."""
    from .. import ba

    refine = make_refine(refine_names, fix_points)
    # check points are triangulated by the simulator itself (sim/checkpoints.py)
    problem = problem.replace(check_xyz=None, check_obs_pixels=None, check_obs_image=None,
                              check_obs_point=None, check_names=None)
    result = ba.solve(problem, refine=refine, gauge=ba.Gauge.controlled(),
                      options=default_options(covariance, loss, max_steps), throw=False)
    s = result.summary
    p = result.problem
    names, cov = (intrinsic_cov_from_report(result.intrinsics_report) if covariance and refine_names
                  else ((), np.zeros((0, 0))))
    pcov = None
    if covariance and point_cov_idx is not None and not fix_points:
        pcov = np.asarray(result.point_covariance(np.asarray(point_cov_idx)))
    return SolveOutcome(
        intrinsics=np.asarray(p.intrinsics[0], float), quat_wxyz=np.asarray(p.quat_wxyz, float),
        translation=np.asarray(p.translation, float), points=np.asarray(p.points, float),
        cov_names=names, intrinsic_cov=cov, rms_px=float(s.rms_px), termination=s.termination,
        iterations=int(s.iterations), sigma0=float(np.nan if s.sigma0 is None else s.sigma0),
        solve_time_s=float(s.solve_time_s), point_cov=pcov, result=result)
