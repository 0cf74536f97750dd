"""What to refine (Refine), how the datum is fixed (Gauge) and how to solve (SolveOptions).

All three are frozen and hashable: they shape the compiled solve (static), so changing them
recompiles while changing the problem's values does not.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

LOSSES = ("trivial", "huber", "cauchy", "soft_l1")
METHODS = ("lm", "gn")
EXECUTIONS = ("auto", "fused", "stepped", "sharded")
LINEAR_SOLVERS = ("auto", "cholesky", "dense_cholesky", "banded_cholesky", "sparse_cholesky",
                  "pcg")
# the command line's short names (`jaxcal adjust --linear-solver dense|banded|sparse`)
LINEAR_SOLVER_ALIASES = {"dense": "dense_cholesky", "banded": "banded_cholesky",
                         "sparse": "sparse_cholesky"}


@dataclasses.dataclass(frozen=True)
class Refine:
    """Free parameters. Fixed ones come back bitwise unchanged.

    intrinsics: names of the model parameters to refine in every intrinsic group ("all" for
        every parameter, () for none), e.g. ("f", "cx", "cy", "k1", "k2", "p1", "p2").
    fixed_cameras: intrinsic groups held fixed entirely.
    poses / fixed_images: refine poses (all but `fixed_images`).
    points / fixed_points: refine tie points (all but `fixed_points`).
    fixed_pose_dofs: single pose unknowns held, as (image, dof) pairs; dof 0-2 the rotation
        increment omega (R = exp(omega) R0: about the axes of the frame the pose maps into),
        3-5 the translation. For pose blocks of residual terms whose rows do not see every
        DOF (a rotation axis has no roll about itself) or that are defined up to a gauge.
    """

    intrinsics: tuple[str, ...] | Literal["all"] = "all"
    fixed_cameras: tuple[int, ...] = ()
    poses: bool = True
    fixed_images: tuple[int, ...] = ()
    points: bool = True
    fixed_points: tuple[int, ...] = ()
    fixed_pose_dofs: tuple[tuple[int, int], ...] = ()

    def __post_init__(self):
        if isinstance(self.intrinsics, list):
            object.__setattr__(self, "intrinsics", tuple(self.intrinsics))
        for name in ("fixed_cameras", "fixed_images", "fixed_points"):
            object.__setattr__(self, name, tuple(int(i) for i in getattr(self, name)))
        object.__setattr__(self, "fixed_pose_dofs",
                           tuple((int(i), int(d)) for i, d in self.fixed_pose_dofs))


@dataclasses.dataclass(frozen=True)
class Gauge:
    """The datum. Never implicit: every solve states one.

    kind:
      "controlled": GCPs and/or camera-position priors define the datum (>= 3 non-collinear
          GCPs, or >= 3 non-collinear position priors, or a combination giving 7 DOF);
          a clear error names the missing constraint otherwise.
      "first_pose_and_scale": free network; the pose of `image` is held and the scale fixed by
          holding the translation component of `scale_image` that a scale change about the
          first centre moves most (a linear minimal constraint; 7 DOF removed).
      "inner": free network with inner constraints. Solved with the first pose and scale
          held (as "first_pose_and_scale"), then moved by the 7-parameter similarity that best
          maps the adjusted points and centres onto their initial values (the minimum-norm
          solution to first order). Intrinsic covariance is gauge invariant.
      "free": no gauge constraint at all; Levenberg-Marquardt damping keeps the steps finite
          (what Ceres does on BAL files). LM only; covariance is computed with the first pose
          and scale held.
    """

    kind: Literal["controlled", "first_pose_and_scale", "inner", "free"] = "controlled"
    image: int = 0
    scale_image: int = 1

    @staticmethod
    def controlled() -> "Gauge":
        return Gauge("controlled")

    @staticmethod
    def first_pose_and_scale(image: int = 0, scale_image: int = 1) -> "Gauge":
        return Gauge("first_pose_and_scale", image, scale_image)

    @staticmethod
    def inner() -> "Gauge":
        return Gauge("inner")

    @staticmethod
    def free(image: int = 0, scale_image: int = 1) -> "Gauge":
        return Gauge("free", image, scale_image)


@dataclasses.dataclass(frozen=True)
class SolveOptions:
    """Solver settings (Ceres-like defaults).

    method: "lm" (Levenberg-Marquardt, Marquardt diagonal damping) or "gn" (Gauss-Newton).
    loss / loss_scale_px: robust loss on the reprojection error (in sigma-scaled pixels).
    max_steps: maximum iterations. ftol: stop when |d cost| / cost < ftol on an accepted step.
    xtol, gtol: step-size and gradient tolerances (Ceres parameter_tolerance, gradient_tolerance).
    linear_solver: how the reduced camera system is solved (jaxcal.ba.linear):
        "dense_cholesky" (lineax Cholesky), "banded_cholesky" (block-tridiagonal in reverse
        Cuthill-McKee order), "sparse_cholesky" (supernodal sparse Cholesky of the
        block-sparse S on the host, jaxcal.ba.sparse), "pcg" (Schur-Jacobi PCG), "cholesky"
        (banded where the camera graph's band makes that clearly cheaper, else dense) or
        "auto" (the path of least predicted cost per LM step on the plan's structure,
        `jaxcal.ba.solver_cost`; rates measured by benchmarks/linear_solver_costs.py).
        "dense", "banded" and "sparse" are short names of the three Cholesky paths (the command line's).
    outlier_sigma / outlier_rounds: iterative rejection of observations whose normalised
        residual exceeds `outlier_sigma` times sigma0, re-solving `outlier_rounds` times (0 = off).
    covariance: compute posterior intrinsic covariance at the solution.
    covariance_inverse: how the covariance inverts the reduced camera system S
        (jaxcal.ba.covariance): "dense" (S^-1 whole), "selected" (S^-1 on the sparse
        factor's pattern: every pose, point and intrinsic block, without the n_c x n_c
        inverse) or "auto" (dense up to covariance.COV_DENSE_MAX camera-side unknowns).
    verbose: print one line per iteration (cost, step norm, lambda).
    devices: shard the observations (and points) over the first `devices` devices JAX sees
        (jaxcal.ba.execution.sharded); 1 = one device.
    execution: how the compiled solve runs (jaxcal.ba.execution): "fused" (one executable),
        "stepped" (one executable per phase of a step, driven from the host), "sharded"
        (over `devices` devices) or "auto" ("sharded" when devices > 1, else "stepped").
        Every choice reaches the same solution; `Summary.execution` records the one used.
    """

    method: Literal["lm", "gn"] = "lm"
    loss: Literal["trivial", "huber", "cauchy", "soft_l1"] = "trivial"
    loss_scale_px: float = 1.0
    max_steps: int = 100
    ftol: float = 1e-6
    xtol: float = 1e-8
    gtol: float = 1e-10
    linear_solver: Literal["auto", "cholesky", "dense_cholesky", "banded_cholesky",
                           "sparse_cholesky", "pcg"] = "auto"
    outlier_sigma: float = 0.0
    outlier_rounds: int = 0
    covariance: bool = True
    covariance_inverse: Literal["auto", "dense", "selected"] = "auto"
    verbose: bool = False
    pcg_max_iterations: int = 500
    """PCG iteration cap per LM step (linear_solver="pcg")."""
    pcg_eta: float = 0.1
    """PCG forcing: stop when |r| <= pcg_eta |b| (Ceres ITERATIVE_SCHUR eta)."""
    initial_radius: float = 1e4
    """Initial trust-region radius (Ceres initial_trust_region_radius); lambda = 1/radius."""
    devices: int = 1
    execution: Literal["auto", "fused", "stepped", "sharded"] = "auto"

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"SolveOptions(method={self.method!r}) must be one of {METHODS}.")
        if self.loss not in LOSSES:
            raise ValueError(f"SolveOptions(loss={self.loss!r}) must be one of {LOSSES}.")
        if self.linear_solver in LINEAR_SOLVER_ALIASES:
            object.__setattr__(self, "linear_solver", LINEAR_SOLVER_ALIASES[self.linear_solver])
        if self.linear_solver not in LINEAR_SOLVERS:
            raise ValueError(f"SolveOptions(linear_solver={self.linear_solver!r}) must be one of {LINEAR_SOLVERS}.")
        if self.covariance_inverse not in ("auto", "dense", "selected"):
            raise ValueError(f"SolveOptions(covariance_inverse={self.covariance_inverse!r}) must "
                             "be 'auto', 'dense' or 'selected'.")
        if self.execution not in EXECUTIONS:
            raise ValueError(f"SolveOptions(execution={self.execution!r}) must be one of {EXECUTIONS}.")
        if not (isinstance(self.devices, int) and self.devices >= 1):
            raise ValueError(f"SolveOptions(devices=...) must be an integer >= 1, got {self.devices!r}.")
        if not self.max_steps > 0:
            raise ValueError(f"SolveOptions(max_steps=...) must be positive, got {self.max_steps}.")
        if not self.loss_scale_px > 0:
            raise ValueError(f"SolveOptions(loss_scale_px=...) must be positive, got {self.loss_scale_px}.")
