"""Parameter blocks: the named unknowns of a solve, their manifolds and Schur ordering.

A solve's unknowns are blocks of a few kinds (`BlockKind`), as in Ceres and GTSAM:

* `POSE`: a rigid transform, 6 tangent unknowns (omega, t) on SO(3) x R^3 with the update
  R = exp(omega) R0 (a left increment), t = t0 + dt; kept on the camera side.
* intrinsics (`intrinsics_kind`): an intrinsic group's solve columns, Euclidean; kept.
* `POINT`: a world point, 3 Euclidean unknowns; eliminated (the Schur complement).

A `ParameterLayout` names ranges of blocks ("image", "sensor", "frame", "X", "camera",
"point", ...), each with its kind, its first index in the kind's array (the solve's pose
rows, intrinsic groups or points) and, for kept blocks, its first flat column of the
camera-side unknowns. Everything that names an unknown to a user (messages about
undetermined unknowns, covariance labels, the unconstrained directions of a singular
system) reads it from the layout, so a rig's frame or a hand-eye X is called by its name,
not by a pose row number.

A problem names its pose rows with `BundleProblem.pose_blocks` ((name, count) ranges; the
default is one range "image"); a rig problem's pose blocks are its sensors and frames
(`jaxcal.model.rig_layout`). A term addresses blocks by their index in the kind's array,
which `ParameterLayout.pose_index(name, i)` (or `BundleProblem.pose_index`) gives; the
solver (`jaxcal.ba.plan.analyze`) builds the layout once per plan (`Plan.layout`).
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class BlockKind:
    """A kind of unknown block: its tangent size, manifold, whether the Schur complement
    eliminates it (points) or keeps it (camera side), and its tangent components' names."""

    name: str
    size: int
    manifold: str  # "SO3xR3" (R = exp(omega) R0, t = t0 + dt) or "Euclidean"
    eliminated: bool
    components: tuple[str, ...]


POSE = BlockKind("pose", 6, "SO3xR3", False, ("wx", "wy", "wz", "tx", "ty", "tz"))
POINT = BlockKind("point", 3, "Euclidean", True, ("X", "Y", "Z"))
# a point that a point-point or camera-point term couples: kept on the camera side
KEPT_POINT = BlockKind("point", 3, "Euclidean", False, ("X", "Y", "Z"))


def intrinsics_kind(param_names) -> BlockKind:
    """The intrinsic block of a model's solve columns (their parameter names, in order)."""
    names = tuple(param_names)
    return BlockKind("intrinsics", len(names), "Euclidean", False, names)


@dataclasses.dataclass(frozen=True)
class BlockRange:
    """`count` blocks of one kind named `name`: blocks first .. first + count - 1 of the
    kind's array; camera-side columns col0 .. col0 + count * size - 1 (-1: eliminated).
    indexed: False for a single named block (labels "X.wx" rather than "X0.wx")."""

    name: str
    kind: BlockKind
    first: int
    count: int
    col0: int
    indexed: bool = True
    ids: tuple[int, ...] | None = None  # the blocks' own indices (kept points: point ids)

    def _id(self, i: int) -> int:
        return i if self.ids is None else self.ids[i]

    def label(self, i: int) -> str:
        """"frame3", or the name alone for a single named block."""
        return f"{self.name}{self._id(i)}" if self.indexed else self.name

    def describe(self, i: int) -> str:
        """"frame 3" (for messages), or the name alone for a single named block."""
        return f"{self.name} {self._id(i)}" if self.indexed else self.name


@dataclasses.dataclass(frozen=True)
class ParameterLayout:
    """The named block ranges of a solve (module docstring); camera-side ranges in flat
    column order (poses, then intrinsic groups), then the points."""

    ranges: tuple[BlockRange, ...]

    @classmethod
    def build(cls, pose_ranges, n_cam: int, intrinsic_names, n_pt: int,
              kept_points=()) -> "ParameterLayout":
        """pose_ranges: ((name, count), ...) in pose-row order (a count-1 range of a name
        other than image / sensor / frame is a single named block); kept_points: the point
        indices kept on the camera side (after the groups; labelled "point17.X")."""
        out, row, col = [], 0, 0
        for name, count in pose_ranges:
            indexed = count != 1 or name in ("image", "sensor", "frame")
            out.append(BlockRange(name, POSE, row, int(count), col, indexed))
            row += int(count)
            col += POSE.size * int(count)
        kind = intrinsics_kind(intrinsic_names)
        out.append(BlockRange("camera", kind, 0, int(n_cam), col))
        col += kind.size * int(n_cam)
        kept = tuple(int(p) for p in kept_points)
        if kept:
            out.append(BlockRange("point", KEPT_POINT, 0, len(kept), col, ids=kept))
        out.append(BlockRange("point", POINT, 0, int(n_pt), -1))
        return cls(tuple(out))

    @property
    def n_c(self) -> int:
        """Camera-side (kept) unknowns."""
        return sum(r.count * r.kind.size for r in self.ranges if not r.kind.eliminated)

    @property
    def num_poses(self) -> int:
        return sum(r.count for r in self.ranges if r.kind is POSE)

    def find(self, name: str) -> BlockRange:
        """The range called `name` ("point": the eliminated points, all of them)."""
        for r in self.ranges:
            if r.name == name and r.kind is not KEPT_POINT:
                return r
        raise KeyError(f"no parameter block named {name!r}; the layout has "
                       f"{[r.name for r in self.ranges]}.")

    def pose_index(self, name: str, i: int = 0) -> int:
        """The pose row of block i of range `name` (what a term's `Blocks.poses` holds)."""
        r = self.find(name)
        if r.kind is not POSE or not 0 <= i < r.count:
            raise IndexError(f"{name!r} has {r.count} pose blocks; asked for block {i}.")
        return r.first + i

    def pose_block(self, row: int) -> tuple[BlockRange, int]:
        """(range, index within it) of pose row `row`."""
        for r in self.ranges:
            if r.kind is POSE and r.first <= row < r.first + r.count:
                return r, row - r.first
        raise IndexError(f"pose row {row} is outside the layout ({self.num_poses} pose blocks).")

    def describe_pose(self, row: int) -> str:
        """"frame 3": the name of pose row `row` for a message."""
        r, i = self.pose_block(row)
        return r.describe(i)

    def column(self, col: int) -> tuple[BlockRange, int, int]:
        """(range, block index within it, component) of flat camera-side column `col`."""
        for r in self.ranges:
            if r.kind.eliminated or not r.count:
                continue
            j = col - r.col0
            if 0 <= j < r.count * r.kind.size:
                return r, j // r.kind.size, j % r.kind.size
        raise IndexError(f"column {col} is outside the camera-side unknowns (0..{self.n_c - 1}).")

    def label(self, col: int) -> str:
        """"frame3.wx", "camera0.f": the name of flat camera-side column `col`."""
        r, i, c = self.column(col)
        return f"{r.label(i)}.{r.kind.components[c]}"

    def labels(self, cols) -> list[str]:
        return [self.label(int(c)) for c in np.asarray(cols).reshape(-1)]


def validate_pose_ranges(pose_blocks, n_img: int) -> None:
    """ValueError unless `pose_blocks` ((name, count), ...) names all n_img pose rows once,
    with distinct non-empty names other than the reserved "camera" and "point"."""
    names = [n for n, _ in pose_blocks]
    counts = [c for _, c in pose_blocks]
    bad = [n for n in names if not isinstance(n, str) or not n or n in ("camera", "point")]
    if bad:
        raise ValueError(f"BundleProblem.pose_blocks: name {bad[0]!r} is empty or reserved "
                         "('camera' and 'point' name intrinsic groups and points).")
    if len(set(names)) != len(names):
        raise ValueError(f"BundleProblem.pose_blocks names a range twice: {names}.")
    if any(int(c) < 1 for c in counts) or sum(int(c) for c in counts) != n_img:
        raise ValueError(f"BundleProblem.pose_blocks counts {counts} must be >= 1 and sum to "
                         f"the {n_img} pose rows (quat_wxyz).")
