"""Certified best-first branch and bound over the face hierarchies of all bodies at once.

Best-first on the certified lower bound of each tree node (its NNLS residual over the node's
bounding cone, docs/DESIGN.md §3.6). Faces enter the heap keyed by their exact residual, so
they leave it in exact residual order: the first face popped is the brute-force optimum and
the first k are the k best (the exact phase). The region is described afterwards at a spatial
resolution: nodes under the threshold that are small enough become one region cell each
instead of being refined to their faces. :func:`assemble` then gathers what the localizer
reports (frontier, per-link mass bounds, cell points) in one pass.

The kernels take small named tuples (numba passes them as one argument each): the query's
:class:`~touchloc.localize.columns.Problem`, the trees' :class:`Nodes`, the run's
:class:`Limits` and the caller-owned :class:`Scratch` buffers (allocated once per Localizer).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from touchloc.localize.columns import face_cols, nnls_scratch, node_cols
from touchloc.localize.heap import pop, push
from touchloc.localize.nnls import nnls_inplace6, nnls_warm6

FACE_DEPTH = 1 << 30  # faces rank deeper than any node: equal keys pop faces first

# status of a branch-and-bound run
COMPLETE, TRUNCATED, BUDGET = 0, 1, 2


class Nodes(NamedTuple):
    """Every body's tree nodes, concatenated (N nodes, global ids; :class:`index.SearchIndex`).

    start/end (N,) global face range; child (N, 2) (-1: leaf); depth (N,); corners (N, 8, 3)
    box corners (body frame, m); ndirs (N, D, 3) cone edges, ndir (N,) of them used; diag (N,)
    box diagonal (m); cen (N, 3) area-weighted centroid (body frame, m); area (N,) m²;
    link (N,) link index of a representative face; body (N,) body index.
    """

    start: np.ndarray
    end: np.ndarray
    child: np.ndarray
    depth: np.ndarray
    corners: np.ndarray
    ndirs: np.ndarray
    ndir: np.ndarray
    diag: np.ndarray
    cen: np.ndarray
    area: np.ndarray
    link: np.ndarray
    body: np.ndarray


class Limits(NamedTuple):
    """The stopping rules of one :func:`branch_and_bound` run (see its docstring).

    k_min faces out before the exact phase may end; tie_cap at most this many (exact ties);
    tie_rank bodies of lower rank are families (no ties collected); region_thr the region's
    threshold (whitened, squared); band_rel the tie band; want_region describe the region;
    region_res m, cells this small are not refined; max_region entries; region_solves /
    family_solves NNLS solves after the first face.
    """

    k_min: int
    tie_cap: int
    tie_rank: int
    region_thr: float
    band_rel: float
    want_region: bool
    region_res: float
    max_region: int
    region_solves: int
    family_solves: int


class Scratch(NamedTuple):
    """Buffers of the search (H = heap budget, P pool, E emitted, C cells, N nodes).

    hk (H,) keys, hd (H,) depths, hi (H,) items of the heap; pool_face (P,), pool_r2 (P,),
    pool_beta (P, ncol) every face evaluated; emit (E,) pool slots of faces popped; cells (C,)
    node ids and cell_key (C,) bounds of the region's cells; counters (8,) the run's results;
    act (N, 6) / nact (N,) each solved node's passive columns (its children's warm start).
    """

    hk: np.ndarray
    hd: np.ndarray
    hi: np.ndarray
    pool_face: np.ndarray
    pool_r2: np.ndarray
    pool_beta: np.ndarray
    emit: np.ndarray
    cells: np.ndarray
    cell_key: np.ndarray
    counters: np.ndarray
    act: np.ndarray
    nact: np.ndarray


class Samples(NamedTuple):
    """The reduced problems of S samples (q, τ) of one contact, stacked (S, nb bodies), that a
    fused search adds up (docs/DESIGN.md §3.15): Mr (S, nb, 6, 6), t (S, nb, 6), perp2
    (S, nb), rank (S, nb) int64, as :class:`~touchloc.localize.columns.Problem` holds one
    sample's; body_rank (nb,) int64 the rank of each body's samples together (what decides
    whether its exact fits form a family). A single-shot search is the stack of one."""

    Mr: np.ndarray
    t: np.ndarray
    perp2: np.ndarray
    rank: np.ndarray
    body_rank: np.ndarray


@njit(cache=True)
def node_raw(Mr, t, rank, b, corners, ndirs, ndir, soft, act, nact, An, x, norms, res, w, pas,
             blk, idx, Lm, y, z):
    """The NNLS part of a node's bound (its bounding cone's fit of body ``b``, lowered by a
    margin for a solve stopped short of the optimum by nearly dependent columns, ≲ 1e-10 of
    ||t||² measured: a bound must never exceed the true projection distance); 0 for a body
    the joints do not move. ``act[:nact]``: guessed passive columns (warm start,
    :func:`nnls.nnls_warm`), overwritten by the final ones. Returns (value, final nact)."""
    r = rank[b]
    if r == 0:
        return 0.0, 0
    nc = node_cols(Mr[b], 6, corners, ndirs, ndir, soft, An)
    v, k = nnls_warm6(An, nc, t[b], x, norms, res, w, pas, blk, idx, Lm, y, z, act, nact)
    tt = 0.0
    for i in range(r):
        tt += t[b, i] * t[b, i]
    return max(v - 1e-9 * tt, 0.0), k


@njit(cache=True)
def quantize(v, quant):
    """``v`` rounded *down* to a multiple of ``quant`` (> 0; 0: unchanged): still a lower
    bound, and nodes that all fit exactly (families of ties on links with few joints) get
    bit-equal keys, so that the deeper-first tie rule dives instead of sweeping the whole
    family level by level in the order of rounding noise."""
    if quant > 0.0:
        return np.floor(v / quant) * quant
    return v


@njit(cache=True)
def node_key(Mr, t, perp2, rank, b, corners, ndirs, ndir, soft, quant, act, nact, An, x,
             norms, res, w, pas, blk, idx, Lm, y, z):
    """A node's bound in one sample: :func:`node_raw` quantized (:func:`quantize`) plus the
    body's ||τ⊥||². Returns (key, final nact)."""
    v, k = node_raw(Mr, t, rank, b, corners, ndirs, ndir, soft, act, nact, An, x, norms, res,
                    w, pas, blk, idx, Lm, y, z)
    return quantize(v, quant) + perp2[b], k


@njit(cache=True)
def nearest_corner(P, n, c):
    # index of the row of P[:n] (n, 3) nearest to point c (3,)
    jb, db = 0, np.inf
    for j in range(n):
        d = 0.0
        for a in range(3):
            u = P[j, a] - c[a]
            d += u * u
        if d < db:
            db, jb = d, j
    return jb


@njit(cache=True)
def closest_dir(D, n, d):
    # index of the row of D[:n] (n, 3) most aligned with direction d (3,)
    eb, sb = 0, -np.inf
    for e in range(n):
        s = D[e, 0] * d[0] + D[e, 1] * d[1] + D[e, 2] * d[2]
        if s > sb:
            sb, eb = s, e
    return eb


@njit(cache=True)
def guess_node(pact, pk, pcorn, pdirs, pndir, ccorn, cdirs, cndir, out):
    """A child's warm start: each of the parent's passive columns (corner j, edge e) mapped
    to the child's column with the nearest corner and the closest edge; returns the count."""
    k = 0
    for i in range(pk):
        c = pact[i]
        if c < 8 * pndir:
            j, e = c // pndir, c % pndir
            col = (nearest_corner(ccorn, 8, pcorn[j]) * cndir
                   + closest_dir(cdirs, cndir, pdirs[e]))
        else:
            col = 8 * cndir + (c - 8 * pndir)
        dup = False
        for q in range(k):
            if out[q] == col:
                dup = True
        if not dup:
            out[k] = col
            k += 1
    return k


@njit(cache=True)
def branch_and_bound(Pr, nodes, roots, lim, scr):
    """:func:`fused_branch_and_bound` of the one sample of ``Pr`` (a single-shot query)."""
    nb = Pr.Mr.shape[0]
    N = scr.act.shape[0]
    sm = Samples(Pr.Mr.reshape((1, nb, 6, 6)), Pr.t.reshape((1, nb, 6)),
                 Pr.perp2.reshape((1, nb)), Pr.rank.reshape((1, nb)), Pr.rank)
    none = np.empty((1, 1))
    fused_branch_and_bound(Pr, sm, np.zeros(1, dtype=np.int64), nodes, roots, lim, scr,
                           scr.act.reshape((1, N, 6)), scr.nact.reshape((1, N)), False, none,
                           none)


@njit(cache=True)
def _key(sm, live, b, nd, parent, corners, ndirs, ndir, soft, quant, act, nact, cached, memo,
         An, x, norms, res, w, pas, blk, idx, Lm, y, z):
    """A node's fused bound: the sum over the ``live`` samples of their bounds (each a lower
    bound of its sample's residual on every face of the node, so the sum bounds their sum),
    quantized (:func:`quantize`), plus their ||τ⊥||². Each sample's warm start is guessed
    from the ``parent``'s passive columns (-1: a root); with ``cached``, the bounds of every
    sample but the last are read from / kept in ``memo`` (W, N) (NaN: not solved yet).
    Returns (key, solves)."""
    raw = 0.0
    p2 = 0.0
    solves = 0
    S = live.shape[0]
    for i in range(S):
        s = live[i]
        p2 += sm.perp2[s, b]
        if sm.rank[s, b] == 0:
            continue
        if cached and i < S - 1 and not np.isnan(memo[s, nd]):
            raw += memo[s, nd]
            continue
        ng = 0
        if parent >= 0:
            ng = guess_node(act[s, parent], nact[s, parent], corners[parent], ndirs[parent],
                            ndir[parent], corners[nd], ndirs[nd], ndir[nd], act[s, nd])
        v, nact[s, nd] = node_raw(sm.Mr[s], sm.t[s], sm.rank[s], b, corners[nd], ndirs[nd],
                                  ndir[nd], soft, act[s, nd], ng, An, x, norms, res, w, pas,
                                  blk, idx, Lm, y, z)
        solves += 1
        if cached:
            memo[s, nd] = v
        raw += v
    return quantize(raw, quant) + p2, solves


@njit(cache=True)
def fused_branch_and_bound(Pr, sm, live, nodes, roots, lim, scr, act, nact, cached, memo_node,
                           memo_face):
    """Best-first branch and bound over the global node and face arrays, in two phases.

    Pr the query's :class:`~touchloc.localize.columns.Problem` (its faces; its maps are
    unused: those of the samples ``sm`` (:class:`Samples`, W slots) whose slots ``live`` (S,)
    lists, oldest first, are fitted; a face's key is the sum of its samples' residuals, its
    coefficients in ``pool_beta`` those of the last sample); act (W, N, 6) / nact (W, N) the
    samples' warm starts; with ``cached``, the bounds (memo_node (W, N)) and residuals
    (memo_face (W, F)) of every sample but the last are kept across runs (NaN: not solved
    yet; the caller clears a slot's when it takes a new sample: a contact's search then
    solves about one sample per node, not S); nodes the trees
    (:class:`Nodes`); roots (k,) root nodes to search (any subset of bodies); lim the run's
    :class:`Limits`; scr its buffers (:class:`Scratch`), results in ``scr.counters``.

    Exact phase: pop until ``k_min`` faces are out and the next key exceeds best +
    ``band_rel`` (or ``tie_cap`` faces are out: ties along one line of action are a handful
    of faces, but families of exact ties on links with few joints can hold thousands; the
    rest of a tie is left to the region). When the best face's body has rank below
    ``tie_rank`` (a family: ties all over a curve of the surface, no line of action to
    order them) no ties beyond ``k_min`` are collected. Faces
    enter the heap keyed by their exact residual and nodes by a certified lower bound, so
    these faces are the brute-force top k in exact order, ties included.
    Without ``want_region`` the search stops there (COMPLETE).

    Region phase: keep popping while keys are under ``region_thr``; a node whose diagonal is
    ≤ ``region_res`` is not refined but recorded as one region cell (cells (C,) node ids,
    cell_key (C,) their bounds: every face in it *may* fit); faces popped are certified
    region members. COMPLETE once the next key exceeds the threshold; TRUNCATED when
    ``max_region`` entries (faces + cells) are out or ``region_solves`` NNLS solves have
    been spent since the first face came out (``family_solves`` when the best face's body
    has rank below ``tie_rank``: its region is a family spread over the link): one budget
    for the rest of the exact phase and the region, which gets what the exact phase left
    (the heap holds the rest, unresolved: still in the region as possible faces). BUDGET
    when a buffer fills.
    counters[0..7] ← emitted, heap size left, nodes expanded, NNLS solves, status, cells,
    certified region faces emitted, solves of the exact phase.

    act / nact: each solved node's final passive columns per sample, the warm start of its
    children's solves (same optima, fewer Lawson–Hanson iterations).
    """
    Mr, t, perp2, rank = sm.Mr, sm.t, sm.perp2, sm.rank
    S = live.shape[0]
    face_body, tri, dirs, nrm, kappa = Pr.face_body, Pr.tri, Pr.dirs, Pr.nrm, Pr.kappa
    start, end, child, depth = nodes.start, nodes.end, nodes.child, nodes.depth
    corners, ndirs, ndir, diag = nodes.corners, nodes.ndirs, nodes.ndir, nodes.diag
    k_min, tie_cap, tie_rank = lim.k_min, lim.tie_cap, lim.tie_rank
    region_thr, band_rel, want_region = lim.region_thr, lim.band_rel, lim.want_region
    region_res, max_region = lim.region_res, lim.max_region
    region_solves, family_solves = lim.region_solves, lim.family_solves
    hk, hd, hi, emit, cells, cell_key = scr.hk, scr.hd, scr.hi, scr.emit, scr.cells, scr.cell_key
    pool_face, pool_r2, pool_beta = scr.pool_face, scr.pool_r2, scr.pool_beta
    counters = scr.counters
    m = dirs.shape[1]
    soft = kappa > 0.0
    ncol_face = 3 * m * (2 if soft else 1)
    ncol = max(ncol_face, 8 * ndirs.shape[1] + (6 if soft else 0))
    quant = 0.5 * band_rel
    family_best = 0
    An, norms, res, w, pas, blk, idx, Lm, y, z = nnls_scratch(6, ncol)
    x = np.zeros(ncol)
    H = hk.shape[0]
    P = pool_r2.shape[0]
    E = emit.shape[0]
    C = cells.shape[0]
    size = 0
    n_pool = 0
    n_emit = 0
    n_region = 0
    n_cells = 0
    expanded = 0
    solves = 0
    solves_exact = -1
    solve_cap = 1 << 62
    solves_first = 0
    exact_done = False
    status = COMPLETE
    best = np.inf
    for i in range(roots.shape[0]):
        nd = roots[i]
        b = face_body[start[nd]]
        key, ns = _key(sm, live, b, nd, -1, corners, ndirs, ndir, soft, quant, act, nact,
                       cached, memo_node, An, x, norms, res, w, pas, blk, idx, Lm, y, z)
        solves += ns
        size = push(hk, hd, hi, size, key, depth[nd], nd)
    while size > 0:
        key = hk[0]
        item = hi[0]
        if n_emit >= k_min and (exact_done or key > best + band_rel or n_emit >= tie_cap):
            if not exact_done:
                exact_done = True
                solves_exact = solves
                solve_cap = solves_first + (region_solves if family_best == 0 else
                                            family_solves)
            if not want_region or key > region_thr:
                break
            if n_region + n_cells >= max_region or solves >= solve_cap:
                status = TRUNCATED
                break
        size = pop(hk, hd, hi, size)
        if item < 0:
            slot = -item - 1
            if n_emit >= E:
                # more exact ties than the buffer holds: the rest stay unresolved
                size = push(hk, hd, hi, size, key, FACE_DEPTH, item)
                status = TRUNCATED
                break
            emit[n_emit] = slot
            n_emit += 1
            if n_emit == 1:
                best = key
                solves_first = solves
                if sm.body_rank[face_body[pool_face[slot]]] < tie_rank:
                    tie_cap = k_min
                    family_best = 1
            if key <= region_thr:
                n_region += 1
            continue
        nd = item
        if exact_done and diag[nd] <= region_res:
            # a small cell under the threshold: one region entry, not refined further
            if n_cells >= C:
                size = push(hk, hd, hi, size, key, depth[nd], nd)
                status = TRUNCATED
                break
            cells[n_cells] = nd
            cell_key[n_cells] = key
            n_cells += 1
            continue
        # body of a node: that of its first face
        b = face_body[start[nd]]
        expanded += 1
        c0 = child[nd, 0]
        if c0 < 0:
            if n_pool + (end[nd] - start[nd]) > P or size + (end[nd] - start[nd]) > H:
                status = BUDGET
                break
            for g in range(start[nd], end[nd]):
                val = 0.0
                for i in range(S):
                    s = live[i]
                    if cached and i < S - 1 and not np.isnan(memo_face[s, g]):
                        val += memo_face[s, g]
                        continue
                    # the last sample's coefficients are kept (its points are reported)
                    xs = pool_beta[n_pool] if i == S - 1 else x
                    if rank[s, b] == 0:
                        v = perp2[s, b]
                        for j in range(ncol_face):
                            xs[j] = 0.0
                    else:
                        face_cols(Mr[s, b], 6, tri[g], dirs[g], nrm[g], kappa, An)
                        # cold, as brute force: the same columns, the same bits
                        v = nnls_inplace6(An, ncol_face, t[s, b], xs, norms, res, w, pas, blk,
                                          idx, Lm, y, z) + perp2[s, b]
                        solves += 1
                    if cached:
                        memo_face[s, g] = v
                    val += v
                pool_face[n_pool] = g
                pool_r2[n_pool] = val
                size = push(hk, hd, hi, size, val, FACE_DEPTH, -(n_pool + 1))
                n_pool += 1
        else:
            if size + 2 > H:
                status = BUDGET
                break
            for c in range(2):
                ch = child[nd, c]
                val, ns = _key(sm, live, b, ch, nd, corners, ndirs, ndir, soft, quant, act,
                               nact, cached, memo_node, An, x, norms, res, w, pas, blk, idx,
                               Lm, y, z)
                solves += ns
                # a child's bound can only tighten its parent's: keep the larger (rounding)
                if val < key:
                    val = key
                size = push(hk, hd, hi, size, val, depth[ch], ch)
    counters[0] = n_emit
    counters[1] = size
    counters[2] = expanded
    counters[3] = solves
    counters[4] = status
    counters[5] = n_cells
    counters[6] = n_region
    counters[7] = solves if solves_exact < 0 else solves_exact


@njit(cache=True)
def assemble(Pr, nodes, scr, size, thr, want, g, r2, n_in, best, cells, ckey, nl):
    """What the localizer reports after :func:`branch_and_bound`, in one compiled pass.

    The frontier left in the heap (``scr``, ``size`` entries) under ``thr`` (when
    ``want``): pending faces (global ids, exact keys) and nodes (bounded keys). Per link
    (``nl`` links) the posterior mass bounds: lo (nl,) = Σ area·exp(−(r² − best)/2) over the
    emitted faces ``g[:n_in]`` and the pending faces, hi (nl,) = lo plus the same over the
    region cells ``cells`` (keys ``ckey``) and the pending nodes (their area, bound). Returns
    (lo, hi, pending faces, nodes = cells then pending nodes, faces under those nodes, world
    points (len(cells), 3) of the cells' area-weighted centroids)."""
    hk, hitem, pool_face = scr.hk, scr.hi, scr.pool_face
    area, face_link, X = Pr.area, Pr.face_link, Pr.X
    node_area, node_link, node_body = nodes.area, nodes.link, nodes.body
    node_cen, start, end = nodes.cen, nodes.start, nodes.end
    npf = 0
    npn = 0
    if want:
        for i in range(size):
            if hk[i] <= thr:
                if hitem[i] < 0:
                    npf += 1
                else:
                    npn += 1
    nc = cells.shape[0]
    pend = np.empty(npf, dtype=np.int64)
    pkey = np.empty(npf)
    nodes = np.empty(nc + npn, dtype=np.int64)
    nkey = np.empty(nc + npn)
    for i in range(nc):
        nodes[i] = cells[i]
        nkey[i] = ckey[i]
    a = 0
    b = nc
    if want:
        for i in range(size):
            if hk[i] <= thr:
                it = hitem[i]
                if it < 0:
                    pend[a] = pool_face[-it - 1]
                    pkey[a] = hk[i]
                    a += 1
                else:
                    nodes[b] = it
                    nkey[b] = hk[i]
                    b += 1
    lo = np.zeros(nl)
    for i in range(n_in):
        lo[face_link[g[i]]] += area[g[i]] * np.exp(-0.5 * (r2[i] - best))
    for i in range(npf):
        lo[face_link[pend[i]]] += area[pend[i]] * np.exp(-0.5 * (pkey[i] - best))
    hi = lo.copy()
    possible = 0
    for i in range(nc + npn):
        nd = nodes[i]
        hi[node_link[nd]] += node_area[nd] * np.exp(-0.5 * (nkey[i] - best))
        possible += end[nd] - start[nd]
    cp = np.empty((nc, 3))
    for i in range(nc):
        nd = cells[i]
        bb = node_body[nd]
        for r in range(3):
            s = X[bb, r, 3]
            for c in range(3):
                s += X[bb, r, c] * node_cen[nd, c]
            cp[i, r] = s
    return lo, hi, pend, nodes, possible, cp
