"""The symbolic part of a sparse Cholesky, on a graph of supervariables (numpy only): the
fill-reducing minimum-degree order, the elimination tree and its postorder, and the relaxed
amalgamation of fundamental supernodes. `sparse.SymbolicCholesky` factors with them and
`solver_cost` counts a factorisation's flops with them, before any solve is built (so this
module imports nothing of the solver)."""

from __future__ import annotations

import numpy as np

# relaxed amalgamation (in scalar columns of the merged supernode, as CHOLMOD's nrelax /
# zrelax): merge a child into its parent when the merged supernode stays at most NRELAX[i]
# columns wide and its share of explicit zeros below ZRELAX[i] (the first: always merge).
# Wide supernodes matter more here than in C: each front costs a few Python-level BLAS calls
# and an extend-add whose volume is ~ flops / width.
NRELAX = (64, 256, 1024)
ZRELAX = (0.8, 0.3, 0.1)


def minimum_degree(adj, size):
    """Minimum degree order of the node graph (degree: scalar columns of the neighbours),
    eliminating with explicit fill (the node graph is small: one node per image or group)."""
    import heapq

    A = [set(a.tolist()) for a in adj]
    uniform = bool(np.all(size == size[0]))

    def degree(x):
        return len(A[x]) if uniform else int(size[list(A[x])].sum()) if A[x] else 0

    alive = np.ones(len(A), bool)
    deg = [degree(i) for i in range(len(A))]
    heap = [(d, i) for i, d in enumerate(deg)]
    heapq.heapify(heap)
    order = []
    while heap:
        d, i = heapq.heappop(heap)
        if not alive[i] or d != deg[i]:
            continue
        alive[i] = False
        order.append(i)
        N = A[i]
        A[i] = set()
        for x in N:
            ax = A[x]
            ax.discard(i)
            ax |= N
            ax.discard(x)
        for x in N:
            deg[x] = degree(x)
            heapq.heappush(heap, (deg[x], x))
    return np.asarray(order, np.int64)


def elimination_tree(adj, order, nn):
    """(parent node (-1: root), the node's column structure below it) of the elimination
    tree in `order`, by symbolic elimination on the node graph."""
    pos = np.empty(nn, np.int64)
    pos[order] = np.arange(nn)
    parent = np.full(nn, -1, np.int64)
    struct = [None] * nn
    pend = [set() for _ in range(nn)]
    for j in order:
        pj = pos[j]
        s = pend[j]
        s.update(x for x in adj[j].tolist() if pos[x] > pj)
        struct[j] = s
        pend[j] = None
        if s:
            p = min(s, key=pos.__getitem__)
            parent[j] = p
            t = pend[p]
            t |= s
            t.discard(p)
    return parent, struct


def postorder(order, parent, nn):
    """The elimination tree's postorder (children in elimination order)."""
    children = [[] for _ in range(nn)]
    for j in order:
        if parent[j] >= 0:
            children[parent[j]].append(j)
    post = []
    for root in (j for j in order if parent[j] < 0):
        stack = [(root, False)]
        while stack:
            v, done = stack.pop()
            if done:
                post.append(v)
            else:
                stack.append((v, True))
                stack.extend((ch, False) for ch in reversed(children[v]))
    return np.asarray(post, np.int64)


def amalgamate(ssize, nstruct, rcount, par_p, nn):
    """Fundamental supernodes merged by relaxed amalgamation (contiguous ranges of the
    postordered nodes): (first node, last node, parent supernode) per supernode."""
    nchild = np.bincount(par_p[par_p >= 0], minlength=nn)
    first = [0]
    for t in range(1, nn):
        if not (par_p[t - 1] == t and nchild[t] == 1 and nstruct[t - 1] == nstruct[t] + 1):
            first.append(t)
    first = np.asarray(first, np.int64)
    last = np.concatenate([first[1:], [nn]]) - 1
    S = len(first)
    sn_of = np.repeat(np.arange(S), last - first + 1)
    sparent = np.where(par_p[last] >= 0, sn_of[np.maximum(par_p[last], 0)], -1)
    ncol = np.array([int(ssize[f:e + 1].sum()) for f, e in zip(first, last)])
    nrow = rcount[last]
    # explicit zeros already in a fundamental supernode (none) and the true entries
    stored = ncol * (ncol + 1) // 2 + ncol * nrow
    zeros = np.zeros(S, np.int64)
    alive = np.ones(S, bool)
    f_of = first.copy()
    for s in range(S - 1):
        p = s + 1
        if sparent[s] != p:
            continue
        cs, cp = ncol[s], ncol[p]
        m_cols = cs + cp
        m_stored = m_cols * (m_cols + 1) // 2 + m_cols * nrow[p]
        z = zeros[s] + zeros[p] + (m_stored - stored[s] - stored[p])
        frac = z / m_stored
        if (m_cols <= NRELAX[0] and frac < ZRELAX[0]) or \
           (m_cols <= NRELAX[1] and frac < ZRELAX[1]) or \
           (m_cols <= NRELAX[2] and frac < ZRELAX[2]):
            alive[s] = False
            ncol[p], stored[p], zeros[p] = m_cols, m_stored, z
            f_of[p] = f_of[s]
    keep = np.flatnonzero(alive)
    sfirst, slast = f_of[keep], last[keep]
    sn_of = np.repeat(np.arange(len(keep)), slast - sfirst + 1)  # postordered node -> supernode
    return sfirst, slast, np.where(par_p[slast] >= 0, sn_of[np.maximum(par_p[slast], 0)], -1)
