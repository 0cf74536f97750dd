"""`jaxcal project` and `jaxcal unproject`: check a camera model from the shell.

    jaxcal project points.csv --model OPENCV --params 500,500,320,240,-0.1,0.01,0,0 --out px.csv
    jaxcal unproject px.csv --model OPENCV --params ... --out rays.npy

Input: CSV (x, y, z per row for project; u, v for unproject; an optional header row; comma,
semicolon, tab or space separated) or .npy of shape (N, 3) / (N, 2). Output (--out, CSV or
.npy by extension; CSV to stdout without --out): project writes u, v, valid; unproject writes
x, y, z, valid -- the point on z = 1 for perspective models, the unit ray for models whose
cam_from_img returns rays (fisheye, EUCM, division, equirectangular; `--unit` forces unit rays
for every model). valid is 1 or 0 (behind the camera / outside the model's domain). Parameters
are in the model's order (`jaxcal models`), pixel origin as estimated, no shift applied.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np


def register(sub) -> None:
    desc = {"project": "Project camera-frame points (x, y, z rows of a CSV, or a .npy of shape (N, 3)) "
                       "to pixels with a camera model; writes u, v, valid (valid 0: behind the camera).",
            "unproject": "Unproject pixels (u, v rows of a CSV, or a .npy of shape (N, 2)) to rays with a "
                         "camera model; writes x, y, z, valid: the point on z = 1 for perspective models, "
                         "the unit ray for fisheye-like ones (or with --unit)."}
    for name, what, cols in (("project", "camera-frame points -> pixels", "x,y,z"),
                             ("unproject", "pixels -> normalized rays", "u,v")):
        p = sub.add_parser(name, help=f"{what} with a camera model",
                           description=desc[name] + " Output: --out .csv or .npy, else CSV on stdout.")
        p.add_argument("input", help=f"CSV ({cols} per row) or .npy file")
        p.add_argument("--model", required=True, help="camera model name (see `jaxcal models`)")
        p.add_argument("--params", required=True,
                       help="parameters in the model's order, comma-separated (see `jaxcal models`)")
        p.add_argument("--out", default=None, help="output .csv or .npy (default: CSV to stdout)")
        p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
        if name == "unproject":
            p.add_argument("--unit", action="store_true",
                           help="write unit rays for every model (default: z = 1 for perspective)")
        p.set_defaults(func=run_project if name == "project" else run_unproject)


def _model_and_params(args):
    from ..camera import get_model
    from ._common import CLIError

    try:
        model = get_model(args.model)
    except ValueError as e:
        raise CLIError(f"--model: {e}") from None
    tokens = [t for t in args.params.replace(";", ",").replace(" ", ",").split(",") if t]
    try:
        params = np.array([float(t) for t in tokens])
    except ValueError:
        raise CLIError(f"--params must be numbers separated by commas, got {args.params!r}.") from None
    if params.size != model.num_params:
        raise CLIError(f"--params: {model.name} expects {model.num_params} values "
                       f"{list(model.param_names)}, got {params.size}.")
    bad = [model.param_names[i] for i in np.flatnonzero(~np.isfinite(params))]
    if bad:
        raise CLIError(f"--params: non-finite value for {bad}; pass finite numbers.")
    return model, params


def _read(path: str, ncol: int) -> np.ndarray:
    from ..io.points import read_points
    from ._common import CLIError

    try:
        return read_points(path, ncol)
    except ValueError as e:
        raise CLIError(str(e)) from None


def _write(args, data: np.ndarray, header: str) -> None:
    from ..io.points import table_csv, write_points

    if args.out is None:
        sys.stdout.write(table_csv(data, header))
        return
    out = _check_out(args)
    write_points(out, data, header)
    print(f"wrote {len(data)} rows to {out}", file=sys.stderr)


def _check_out(args) -> Path:
    """--out as a file that may be written: refused before any work otherwise."""
    from ._common import CLIError

    out = Path(args.out)
    if out.is_dir():
        raise CLIError(f"--out {out} is a folder; give a .csv or .npy file name.")
    if out.exists() and not args.overwrite:
        raise CLIError(f"--out {out} exists; pass --overwrite to replace it.")
    parent = out.absolute().parent
    if not parent.is_dir():
        raise CLIError(f"--out {out}: folder {parent} does not exist.")
    if not os.access(parent, os.W_OK):
        raise CLIError(f"--out {out}: cannot write in {parent}.")
    return out


def run_project(args) -> int:
    from ..io.points import project_table

    model, params = _model_and_params(args)
    if args.out is not None:
        _check_out(args)
    _write(args, project_table(model, params, _read(args.input, 3)), "u,v,valid")
    return 0


def run_unproject(args) -> int:
    from ..io.points import unproject_table

    model, params = _model_and_params(args)
    if args.out is not None:
        _check_out(args)
    _write(args, unproject_table(model, params, _read(args.input, 2), unit=args.unit), "x,y,z,valid")
    return 0
