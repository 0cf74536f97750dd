"""Corners detected elsewhere, for `jaxcal calibrate --corners FILE`.

Two formats:

* ``.npz``: ``object_points`` (views x points x 3, board coordinates; or points x 3, one board
  for every view), ``image_points`` (views x points x 2, px, OpenCV's convention: the centre of
  the top-left pixel is (0, 0)), ``image_size`` (w, h); optional ``image_names`` (views,).
  Image points that are NaN mark corners not seen in that view (they are dropped with their
  board points).
* OpenCV FileStorage (``.xml``, ``.yml``, ``.yaml``, ``.json``) with the nodes ``objectPoints``
  and ``imagePoints`` (sequences of n x 1 3- and 2-channel matrices, one per view; one
  objectPoints entry may serve every view) and ``imageSize`` (w h), as OpenCV's omnidir and
  calibration samples write them (cv2.FileStorage reads them).

Malformed files raise `jaxcal.io.FormatError` naming the file, and the view (0-based index, as
stored) whose counts disagree.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from ..io import FormatError

NPZ_KEYS = ("object_points", "image_points", "image_size")
STORAGE_KEYS = ("objectPoints", "imagePoints", "imageSize")
STORAGE_SUFFIXES = (".xml", ".yml", ".yaml", ".json")


@dataclasses.dataclass
class CornerView:
    """One view's corners: what `calibrate_views` takes (a Detection-like object)."""

    image: str
    pixels: np.ndarray  # (n, 2) px, OpenCV convention
    object_points: np.ndarray  # (n, 3) board coordinates
    point_ids: np.ndarray  # (n,) index into the view's stored points
    found: bool = True
    message: str = ""


@dataclasses.dataclass
class CornerSet:
    path: str
    width: int
    height: int
    views: list[CornerView]

    @property
    def image_names(self) -> list[str]:
        return [v.image for v in self.views]


def read_corners(path: str | os.PathLike) -> CornerSet:
    """Read a corners file (format from the suffix: .npz, or FileStorage .xml/.yml/.yaml/.json)."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "corners file not found")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        obj, img, size, names = _read_npz(path)
    elif suffix in STORAGE_SUFFIXES:
        obj, img, size, names = _read_storage(path)
    else:
        raise FormatError(path, None, f"unknown corners format {suffix or '(no suffix)'!r}: expected "
                                      f".npz or an OpenCV FileStorage .xml/.yml/.yaml/.json")
    return _assemble(path, obj, img, size, names)


def _read_npz(path: Path):
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise FormatError(path, None, f"not a readable .npz file ({e})") from None
    missing = [k for k in NPZ_KEYS if k not in data]
    if missing:
        raise FormatError(path, None, f"missing array(s) {', '.join(missing)}; a corners .npz holds "
                                      f"{', '.join(NPZ_KEYS)} (and optionally image_names)",
                          token=", ".join(sorted(data)) or None)
    obj, img = data["object_points"], data["image_points"]
    for key, a, d in (("object_points", obj, 3), ("image_points", img, 2)):
        if not np.issubdtype(a.dtype, np.number):
            raise FormatError(path, None, f"{key} must be numeric, got dtype {a.dtype}")
        ok = (a.ndim == 3 and a.shape[2] == d) or (key == "object_points" and a.ndim == 2 and a.shape[1] == d)
        if not ok:
            shape = "views x points x 3 (or points x 3)" if d == 3 else "views x points x 2"
            raise FormatError(path, None, f"{key} must have shape {shape}, got {a.shape}")
    if obj.ndim == 2:
        obj = np.broadcast_to(obj, (len(img),) + obj.shape)
    names = None
    if "image_names" in data:
        names = [str(s) for s in np.asarray(data["image_names"]).ravel()]
        if len(names) != len(img):
            raise FormatError(path, None, f"image_names holds {len(names)} names for {len(img)} views "
                                          f"of image_points")
    return list(obj), list(img), data["image_size"], names


def _read_storage(path: Path):
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as e:
        msg = str(e).strip().splitlines()[-1] if str(e).strip() else "parse error"
        raise FormatError(path, None, f"not a readable OpenCV FileStorage file ({msg})") from None
    try:
        if not fs.isOpened():
            raise FormatError(path, None, "not a readable OpenCV FileStorage file")
        nodes = {k: fs.getNode(k) for k in STORAGE_KEYS}
        missing = [k for k, n in nodes.items() if n.empty()]
        if missing:
            raise FormatError(path, None, f"missing node(s) {', '.join(missing)}; expected "
                                          f"{', '.join(STORAGE_KEYS)} as OpenCV's omnidir samples write them")
        obj = _mats(path, "objectPoints", nodes["objectPoints"], 3)
        img = _mats(path, "imagePoints", nodes["imagePoints"], 2)
        size_node = nodes["imageSize"]
        if size_node.isSeq():
            size = [size_node.at(i).real() for i in range(size_node.size())]
        else:
            size = size_node.mat()
            size = [] if size is None else size
    finally:
        fs.release()
    if len(obj) == 1 and len(img) > 1:  # one board for every view
        obj = obj * len(img)
    return obj, img, size, None


def _mats(path: Path, key: str, node, channels: int) -> list[np.ndarray]:
    """A sequence of matrices (n x 1 with `channels` channels, or n x channels) as (n, channels)."""
    items = [node.at(i) for i in range(node.size())] if node.isSeq() else [node]
    out = []
    for i, it in enumerate(items):
        m = it.mat()
        if m is None:
            raise FormatError(path, None, f"{key}[{i}] (view {i}) is not a matrix")
        m = np.asarray(m, np.float64)
        if m.size % channels:
            raise FormatError(path, None, f"{key}[{i}] (view {i}) holds {m.size} numbers, not a whole "
                                          f"number of {channels}-vectors", token=str(m.shape))
        out.append(m.reshape(-1, channels))
    return out


def _assemble(path: Path, obj, img, size, names) -> CornerSet:
    size = np.asarray(size, np.float64).ravel()
    if size.shape != (2,) or not np.all(np.isfinite(size)) or np.any(size <= 0) or np.any(size != np.round(size)):
        raise FormatError(path, None, "image size must be two positive whole numbers (w, h)",
                          token=str(size.tolist()))
    if len(obj) != len(img):
        raise FormatError(path, None, f"object points hold {len(obj)} views but image points "
                                      f"{len(img)}: one set of board points per view")
    if len(img) == 0:
        raise FormatError(path, None, "no views")
    w, h = int(size[0]), int(size[1])
    views = []
    for i, (o, p) in enumerate(zip(obj, img)):
        o, p = np.asarray(o, np.float64), np.asarray(p, np.float64)
        if len(o) != len(p):
            raise FormatError(path, None, f"view {i}: {len(o)} object points but {len(p)} image "
                                          f"points; each image point needs its board point")
        if not np.all(np.isfinite(o)):
            raise FormatError(path, None, f"view {i}: object points contain NaN/inf")
        seen = np.all(np.isfinite(p), axis=1)
        name = names[i] if names is not None else f"view{i:03d}"
        views.append(CornerView(name, p[seen], o[seen], np.flatnonzero(seen)))
    return CornerSet(str(path), w, h, views)


def calibrate_corners(path, *, model="OPENCV", fix=(), engine="auto", reject_outliers=False,
                      holdout=0, log=None):
    """`calibrate_views` on a corners file (a path, or a `CornerSet` already read); returns
    (CalibrationResult, CornerSet)."""
    from .calibrate import calibrate_views

    corners = path if isinstance(path, CornerSet) else read_corners(path)
    result = calibrate_views(corners.views, corners.width, corners.height, model=model, fix=fix,
                             engine=engine, reject_outliers=reject_outliers, holdout=holdout,
                             image_names=corners.image_names, log=log)
    return result, corners
