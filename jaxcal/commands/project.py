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

import io
import sys
from pathlib import Path

import numpy as np


def register(sub) -> None:
    for name, what, cols in (("project", "camera-frame points -> pixels", "x,y,z"),
                             ("unproject", "pixels -> normalized rays", "u,v")):
        p = sub.add_parser(name, help=f"{what} with a camera model")
        p.add_argument("input", help=f"CSV ({cols} per row) or .npy file")
        p.add_argument("--model", required=True, help="camera model name (see `jaxcal models`)")
        p.add_argument("--params", required=True,
                       help="parameters in the model's order, comma-separated (see `jaxcal models`)")
        p.add_argument("--out", default=None, help="output .csv or .npy (default: CSV to stdout)")
        p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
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
    from ._common import CLIError

    p = Path(path)
    if not p.is_file():
        raise CLIError(f"{path}: no such file.")
    if p.suffix.lower() == ".npy":
        try:
            a = np.load(p, allow_pickle=False)
        except ValueError as e:
            raise CLIError(f"{path}: not a readable .npy array ({e}).") from None
        if a.ndim != 2 or a.shape[1] != ncol:
            raise CLIError(f"{path}: expected an array of shape (N, {ncol}), got {a.shape}.")
        a = np.asarray(a, dtype=np.float64)
        rows = np.flatnonzero(~np.isfinite(a).all(1))
        if rows.size:
            raise CLIError(f"{path}: row {rows[0]} contains NaN/inf: {a[rows[0]].tolist()}.")
        return a
    out = []
    for lineno, line in enumerate(p.read_text().splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = [f for f in s.replace(";", ",").replace("\t", ",").replace(" ", ",").split(",") if f]
        try:
            vals = [float(f) for f in fields]
        except ValueError:
            if not out:  # a header row
                continue
            raise CLIError(f"{path}:{lineno}: expected {ncol} numbers, got {s!r}.") from None
        if len(vals) != ncol:
            raise CLIError(f"{path}:{lineno}: expected {ncol} values per row, got {len(vals)} ({s!r}).")
        if not np.isfinite(vals).all():
            raise CLIError(f"{path}:{lineno}: NaN/inf in {s!r}; pass finite coordinates.")
        out.append(vals)
    if not out:
        raise CLIError(f"{path}: no data rows.")
    return np.array(out, dtype=np.float64)


def _write(args, data: np.ndarray, header: str) -> None:
    from ._common import CLIError, atomic_write_text

    if args.out is None:
        np.savetxt(sys.stdout, data, delimiter=",", header=header, comments="", fmt="%.17g")
        return
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise CLIError(f"--out {out} exists; pass --overwrite to replace it.")
    if out.suffix.lower() == ".npy":
        buf = io.BytesIO()
        np.save(buf, data)
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.write_bytes(buf.getvalue())
        tmp.replace(out)
    else:
        s = io.StringIO()
        np.savetxt(s, data, delimiter=",", header=header, comments="", fmt="%.17g")
        atomic_write_text(out, s.getvalue())
    print(f"wrote {len(data)} rows to {out}", file=sys.stderr)


def run_project(args) -> int:
    from ..camera import img_from_cam

    model, params = _model_and_params(args)
    pts = _read(args.input, 3)
    uv, valid = img_from_cam(model, params, pts)
    _write(args, np.column_stack([np.asarray(uv), np.asarray(valid, dtype=np.float64)]), "u,v,valid")
    return 0


def run_unproject(args) -> int:
    from ..camera import cam_ray_from_img

    model, params = _model_and_params(args)
    pix = _read(args.input, 2)
    rays, valid = cam_ray_from_img(model, params, pix)
    rays, valid = np.asarray(rays), np.asarray(valid)
    if model.ray_kind == "plane" and not args.unit:
        z = np.where(valid & (rays[:, 2] > 0), rays[:, 2], 1.0)
        rays = np.where(valid[:, None], rays / z[:, None], rays)
    _write(args, np.column_stack([rays, valid.astype(np.float64)]), "x,y,z,valid")
    return 0
