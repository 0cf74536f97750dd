"""Point tables of `jaxcal project` / `jaxcal unproject`: CSV or .npy in, CSV or .npy out.

Input: CSV (one point per row: x, y, z or u, v; an optional header row; comma, semicolon, tab
or space separated; lines starting with # are skipped) or .npy of shape (N, ncol). Errors are
ValueErrors of one line naming the file, the line and what is wrong. Output tables end with a
`valid` column (1 or 0); see `project_table` and `unproject_table`.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .._fileio import atomic_write_bytes, atomic_write_text


def read_points(path: str, ncol: int) -> np.ndarray:
    """(N, ncol) float64 rows of a CSV or .npy file; ValueError for missing files, wrong
    shapes, unparsable or non-finite values."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{path}: no such file.")
    if p.suffix.lower() == ".npy":
        with open(p, "rb") as f:
            magic = f.read(6)
        if magic != b"\x93NUMPY":
            raise ValueError(f"{path}: not a .npy file (no NumPy header); write it with numpy.save, "
                             f"or give a CSV file.")
        try:
            a = np.load(p, allow_pickle=False)
        except ValueError as e:
            why = "an object array" if "pickle" in str(e) else str(e)
            raise ValueError(f"{path}: not a readable numeric .npy array ({why}); save a float array.") from None
        except (EOFError, OSError) as e:
            raise ValueError(f"{path}: truncated or corrupt .npy file ({e}).") from None
        if a.dtype.kind not in "biuf":
            raise ValueError(f"{path}: expected a numeric array, got dtype {a.dtype}.")
        if a.ndim != 2 or a.shape[1] != ncol:
            raise ValueError(f"{path}: expected an array of shape (N, {ncol}), got {a.shape}.")
        a = np.asarray(a, dtype=np.float64)
        rows = np.flatnonzero(~np.isfinite(a).all(1))
        if rows.size:
            raise ValueError(f"{path}: row {rows[0]} contains NaN/inf: {a[rows[0]].tolist()}.")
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
            raise ValueError(f"{path}:{lineno}: expected {ncol} numbers, got {s!r}.") from None
        if len(vals) != ncol:
            raise ValueError(f"{path}:{lineno}: expected {ncol} values per row, got {len(vals)} ({s!r}).")
        if not np.isfinite(vals).all():
            raise ValueError(f"{path}:{lineno}: NaN/inf in {s!r}; pass finite coordinates.")
        out.append(vals)
    if not out:
        raise ValueError(f"{path}: no data rows.")
    return np.array(out, dtype=np.float64)


def table_csv(data: np.ndarray, header: str) -> str:
    """The CSV text of a table: one header line, then full-precision (%.17g) rows."""
    s = io.StringIO()
    np.savetxt(s, data, delimiter=",", header=header, comments="", fmt="%.17g")
    return s.getvalue()


def write_points(path, data: np.ndarray, header: str) -> Path:
    """Write a table atomically as .npy (by suffix) or CSV (`table_csv`, `header` first)."""
    out = Path(path)
    if out.suffix.lower() == ".npy":
        buf = io.BytesIO()
        np.save(buf, data)
        atomic_write_bytes(out, buf.getvalue())
    else:
        atomic_write_text(out, table_csv(data, header))
    return out


def project_table(model, params, points_cam) -> np.ndarray:
    """(N, 3) table u, v, valid of camera-frame points (N, 3): `jaxcal.camera.img_from_cam`,
    pixel origin as the parameters were estimated."""
    from ..camera import img_from_cam

    uv, valid = img_from_cam(model, params, points_cam)
    return np.column_stack([np.asarray(uv), np.asarray(valid, dtype=np.float64)])


def unproject_table(model, params, pixels, unit: bool = False) -> np.ndarray:
    """(N, 4) table x, y, z, valid of pixels (N, 2): the point on z = 1 for perspective models
    (ray_kind "plane"), the unit ray for models whose cam_from_img returns rays, or for every
    model with `unit`."""
    from ..camera import cam_ray_from_img, get_model

    rays, valid = cam_ray_from_img(model, params, pixels)
    rays, valid = np.asarray(rays), np.asarray(valid)
    if get_model(model).ray_kind == "plane" and not unit:
        z = np.where(valid & (rays[:, 2] > 0), rays[:, 2], 1.0)
        rays = np.where(valid[:, None], rays / z[:, None], rays)
    return np.column_stack([rays, valid.astype(np.float64)])
