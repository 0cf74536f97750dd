"""Small batched array kernels of the BA core (XLA:CPU-friendly forms, chosen by benchmark).

Tiny batched products are written as broadcast-and-sum: XLA CPU lowers the equivalent einsums
to batched dots, which are slower at these sizes (a few rows and columns per item, very many
items).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def segsum(data, idx, n):
    """segment_sum into n segments; index n is a dump slot (dropped)."""
    return jax.ops.segment_sum(data, idx, num_segments=n + 1)[:n]


def bmm(A, B):
    """einsum('nik,nkl->nil') for a small contracted k."""
    return sum(A[:, :, k, None] * B[:, None, k, :] for k in range(A.shape[2]))


def btb(A, B):
    """einsum('nri,nrj->nij') (A^T B per item) for a small row count r."""
    return sum(A[:, r, :, None] * B[:, r, None, :] for r in range(A.shape[1]))


def bmv(A, x):
    """einsum('nri,ni->nr'), unrolled: XLA CPU's reduce over a small inner axis is slower."""
    return sum(A[:, :, i] * x[:, None, i] for i in range(A.shape[2]))


def btv(A, e):
    """einsum('nri,nr->ni'), unrolled (faster than the reduce on XLA CPU, as `bmv`)."""
    return sum(A[:, r, :] * e[:, r, None] for r in range(A.shape[1]))


def btv_reduce(A, e):
    """einsum('nri,nr->ni') as a reduction: for freshly computed A (the Jacobian kernel's
    output), where the unrolled form lets XLA fuse, and so recompute, the kernel into every
    consumer (the Jacobian would be evaluated once per use)."""
    return jnp.sum(A * e[:, :, None], axis=1)


def outer_sum3(Z, W):
    """sum_j Z[:, :, j] W[:, :, j]^T per item: (n, m, 3) x (n, m, 3) -> (n, m, m)."""
    return sum(Z[:, :, None, j] * W[:, None, :, j] for j in range(3))


def scan_segment_sum(fn, idx, seg, num_segments, chunk=512, sorted_=False):
    """sum_k fn(idx[k]) into segments seg[k], in cache-sized chunks (lax.scan), so the
    per-item blocks are never materialised all at once. idx: tuple of int arrays (gathered by
    fn), seg: int array; padded in-graph to whole chunks with a dump segment."""
    n = seg.shape[0]
    pad = (-n) % chunk
    idx = tuple(jnp.pad(i, (0, pad)) for i in idx)
    seg = jnp.pad(seg, (0, pad), constant_values=num_segments)
    xs = tuple(i.reshape(-1, chunk) for i in idx) + (seg.reshape(-1, chunk),)
    struct = jax.eval_shape(fn, *(i[:chunk] for i in idx))

    def body(acc, x):
        *ii, sg = x
        return acc.at[sg].add(fn(*ii), indices_are_sorted=sorted_), None

    acc0 = jnp.zeros((num_segments + 1,) + struct.shape[1:], struct.dtype)
    acc, _ = jax.lax.scan(body, acc0, xs)
    return acc[:-1]


def inv3(A):
    """Closed-form inverse of a batch of 3x3 matrices."""
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    d, e, f = A[..., 1, 0], A[..., 1, 1], A[..., 1, 2]
    g, h, i = A[..., 2, 0], A[..., 2, 1], A[..., 2, 2]
    co = jnp.stack([
        jnp.stack([e * i - f * h, c * h - b * i, b * f - c * e], -1),
        jnp.stack([f * g - d * i, a * i - c * g, c * d - a * f], -1),
        jnp.stack([d * h - e * g, b * g - a * h, a * e - b * d], -1)], -2)
    det = a * co[..., 0, 0] + b * co[..., 1, 0] + c * co[..., 2, 0]
    return co / det[..., None, None]


def ext(x):
    """x with one zero row appended (the dump slot of gathers by a column index == n)."""
    return jnp.concatenate([x, jnp.zeros((1,) + x.shape[1:], x.dtype)])
