"""The optional extras of `jaxcal colmap-check`: the COLMAP model adjusted again with GCPs and
check points (controlled gauge) and/or another camera model (an exact embedding, every parameter
of the new model refined), and the check of all the command's inputs before any work.
"""

from __future__ import annotations

from pathlib import Path

from .._fileio import atomic_write_json


def check_options(model_dir, *, loss_scale=1.0, max_steps=100, model=None, gcp=None, check=(),
                  model_change=None) -> None:
    """Validate `crosscheck`'s and `extras`' inputs before any work (ValueError, one line): the
    model folder, --model / --model-change names, --loss-scale, --max-iterations and the GCP
    file against the model (COLMAP would otherwise stop in a Ceres "Check failed" after the
    whole cross-check)."""
    import math

    from ..camera import get_model
    from ..io.colmap import load_reconstruction

    if not (isinstance(max_steps, int) and max_steps > 0):
        raise ValueError(f"--max-iterations must be a positive integer, got {max_steps}.")
    if not (math.isfinite(loss_scale) and loss_scale > 0):
        raise ValueError(f"--loss-scale must be a positive number of pixels, got {loss_scale:g}.")
    for flag, name in (("--model", model), ("--model-change", model_change)):
        if name is not None and not (flag == "--model" and name == "auto"):
            try:
                get_model(name)
            except ValueError as e:
                raise ValueError(f"{flag}: {e}") from None
    if check and not gcp:
        raise ValueError("--check needs --gcp FILE.")
    rec0, _ = load_reconstruction(model_dir)
    if gcp or model_change:
        _extras_problem(rec0, model_dir, gcp=gcp, check=check, model=model, model_change=model_change)


def _extras_problem(rec0, model_dir, *, gcp, check, model, model_change):
    """(problem, gauge) of `extras`: the model read as `model_change`, GCPs attached."""
    from .. import ba
    from ..io.colmap import read_colmap
    from ..io.gcp import attach_control, read_control_file

    problem = read_colmap(rec0, model=model_change or model)
    problem = problem.replace(meta={**problem.meta, "colmap": {**problem.meta["colmap"],
                                                              "model_dir": str(Path(model_dir).resolve())}})
    gauge = ba.Gauge.first_pose_and_scale(0, 1)
    if gcp:
        cp = read_control_file(gcp)
        if check:
            unknown = sorted(set(check) - set(cp.names))
            if unknown:
                raise ValueError(f"--check {','.join(unknown)}: not in {gcp} (its points: "
                                 f"{', '.join(list(cp.names)[:10])}).")
            cp = cp.as_check(set(check))
        problem = attach_control(problem, cp)
        gauge = ba.Gauge.controlled()
    return problem, gauge


def extras(model_dir, out_dir, *, gcp=None, check=(), model=None, model_change=None, loss="trivial",
           loss_scale=1.0, max_steps=100, progress=None) -> dict:
    """Photogrammetric re-adjustment: optional model change (exact embedding, all parameters of
    the new model refined) and GCP/check points (controlled gauge). Writes out_dir/model/ and
    out_dir/report.json; returns the report. `progress(msg)` as in `crosscheck`."""
    from .. import ba
    from ..io.colmap import load_reconstruction, write_colmap

    progress = progress or (lambda msg: None)
    out = Path(out_dir)
    rec0, fmt = load_reconstruction(model_dir)
    problem, gauge = _extras_problem(rec0, model_dir, gcp=gcp, check=check, model=model,
                                     model_change=model_change)
    progress(f"extras: {problem.model}, gauge {gauge.kind}, {0 if problem.gcp_point is None else len(problem.gcp_point)} GCPs")
    result = ba.solve(problem, refine=ba.Refine(intrinsics="all"), gauge=gauge,
                      options=ba.SolveOptions(loss=loss, loss_scale_px=loss_scale, max_steps=max_steps),
                      throw=False)
    write_colmap(result.problem, out / "model", fmt, reference=rec0)
    report = result.report()
    atomic_write_json(out / "report.json", report)
    progress(f"extras: {result.summary.brief()} -> {out}/model")
    return report
