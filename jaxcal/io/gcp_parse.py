"""What the control-point readers share: number tokens, sigma rows, merging the rows of one
point, the XML tree, OpenSfM's normalized pixels, image-name lookup, and the check that every
observation lies inside its image. Formats and conventions in `jaxcal.io.gcp`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._errors import FormatError

if TYPE_CHECKING:
    from .gcp import ControlPoints


def _num(path, ln, tok, what):
    try:
        v = float(tok)
    except ValueError:
        raise FormatError(path, ln, f"expected a number for {what}", token=tok) from None
    if not np.isfinite(v):
        raise FormatError(path, ln, f"{what} must be finite", token=tok)
    return v


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _fmt(v: float) -> str:
    """70 -> '70.0', 340594.082 -> '340594.082' (mm resolution, no trailing zeros)."""
    s = f"{v:.6f}".rstrip("0")
    return s + "0" if s.endswith(".") else s


def _pixel_shift(pixel_origin: str) -> float:
    if pixel_origin not in ("colmap", "opencv"):
        raise ValueError(f"pixel_origin={pixel_origin!r} must be 'colmap' or 'opencv'.")
    return 0.0 if pixel_origin == "colmap" else 0.5


def _sigma_rows(n, sigma_m, sigma_z_m):
    sz = sigma_m if sigma_z_m is None else sigma_z_m
    if not (sigma_m > 0 and sz > 0):
        raise ValueError(f"sigma_m={sigma_m}, sigma_z_m={sigma_z_m} must be > 0 m.")
    return np.tile([sigma_m, sigma_m, sz], (n, 1)).astype(np.float64)


def _lines(lns) -> str:
    return f"line {lns[0]}" if len(lns) == 1 else "lines " + ", ".join(map(str, lns))


def _merge_rows(path, label, rows, axes, tol, limit, unit):
    """Median of conflicting coordinates of one point. rows: [(line, (x, y, z))]; axes: which
    axes may differ, each (index, word). Returns (xyz, warning or None); >= limit -> FormatError."""
    xyz = np.array([r[1] for r in rows], np.float64)
    out = xyz[0].copy()
    parts = []
    for ax, word in axes:
        vals = xyz[:, ax]
        if np.ptp(vals) <= tol[ax]:
            continue
        lo, hi = int(np.argmin(vals)), int(np.argmax(vals))
        if np.ptp(vals) >= limit[ax]:
            a, b = sorted((lo, hi))
            raise FormatError(path, rows[b][0], f"{label}: {word} {_fmt(vals[a])} (line {rows[a][0]}) and "
                              f"{_fmt(vals[b])} (line {rows[b][0]}) differ by {_fmt(abs(vals[a] - vals[b]))} "
                              f"{unit[ax]} (>= {_fmt(limit[ax])}): these rows are not one point; fix the "
                              f"coordinates or give the rows different gcp_names")
        distinct = []
        for k, v in enumerate(vals):
            for d in distinct:
                if abs(d[0] - v) <= tol[ax]:
                    d[1].append(rows[k][0])
                    break
            else:
                distinct.append((v, [rows[k][0]]))
        out[ax] = float(np.median(vals))
        parts.append(f"{word} " + ", ".join(f"{_fmt(v)} ({_lines(lns)})" for v, lns in distinct)
                     + f"; using the median {_fmt(out[ax])} {unit[ax]}")
    return out, (f"{label}: " + "; ".join(parts) if parts else None)


def _opensfm_pixels(proj, w, h):
    """OpenSfM normalized image coordinates -> pixels, COLMAP origin (top-left pixel centre at
    0.5): OpenSfM's own pixels are n * max(w, h) - 0.5 + (w, h) / 2 (features.py), plus 0.5."""
    proj = np.asarray(proj, np.float64)
    return proj * max(w, h) + np.array([w, h], np.float64) / 2.0


def _lookup(table: dict, name: str):
    """table[name], matched on the full name, the file name, then the name without extension."""
    if name in table:
        return table[name]
    base = {os.path.basename(k): v for k, v in table.items()}
    b = os.path.basename(name)
    if b in base:
        return base[b]
    stem = {os.path.splitext(k)[0]: v for k, v in base.items()}
    return stem.get(os.path.splitext(b)[0])


def _xml_tree(path):
    """Parse XML into nested (tag, attrs, line, children, text) tuples, with source lines."""
    from xml.parsers import expat

    root = ("", {}, 0, [], [])
    stack = [root]
    parser = expat.ParserCreate()

    def start(tag, attrs):
        node = (tag, attrs, parser.CurrentLineNumber, [], [])
        stack[-1][3].append(node)
        stack.append(node)

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda tag: stack.pop()
    parser.CharacterDataHandler = lambda data: stack[-1][4].append(data)
    try:
        parser.Parse(Path(path).read_bytes(), True)
    except expat.ExpatError as e:
        raise FormatError(path, e.lineno, f"not valid XML: {expat.ErrorString(e.code)}") from None
    return root


def _kids(node, tag):
    return [c for c in node[3] if c[0] == tag]


def _is_number_row(s: str) -> bool:
    tok = s.split()
    try:
        [float(t) for t in tok[:3]]
        return len(tok) >= 3
    except ValueError:
        return False


def check_pixels(control: ControlPoints, image_sizes: dict) -> None:
    """Raise FormatError(source, line, ...) for the first observation outside its image:
    0 <= u <= w and 0 <= v <= h (COLMAP origin). `image_sizes` {name: (w, h)}; images missing
    from it are not checked. Normalized (OpenSfM) observations are converted first."""
    for k, name in enumerate(control.obs_image_name):
        size = _lookup(image_sizes, name)
        if size is None:
            continue
        w, h = float(size[0]), float(size[1])
        u, v = control.obs_pixels[k]
        if control.pixels_normalized:
            u, v = _opensfm_pixels((u, v), w, h)
        if not (0.0 <= u <= w and 0.0 <= v <= h):
            ln = int(control.obs_line[k])
            raise FormatError(control.source or "<control points>", ln or None,
                              f"pixel ({_fmt(u)}, {_fmt(v)}) lies outside image {name} ({w:g} x {h:g}) "
                              f"(point {control.names[control.obs_point[k]]!r}; top-left pixel centre "
                              f"at 0.5): check the image name, the pixel origin and whether the "
                              f"pixels refer to resized images")
