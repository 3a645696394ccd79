"""Compiled search kernels: single-q kinematics, row-space reduction, brute force, branch and bound.

Everything per query runs in numba: forward kinematics and the bodies' wrench-to-torque maps
(:func:`body_maps`, tested against :mod:`touchloc.localize.kinematics`), the whitened SVD
reduction of each body's map (:func:`reduce_bodies`), and the two
searches over the faces of all bodies at once:

- :func:`brute_force`: every face, C = M·Gᵀ built column by column inside the loop (no
  (F, r, m) intermediate) and solved by :func:`nnls.nnls_inplace6` (every body's problem
  padded to 6 rows with zeros: the kernels' loops have fixed bounds).
- :func:`branch_and_bound`: best-first on the certified lower bound of each tree node (its
  NNLS residual over the node's bounding cone, DESIGN §3). Faces enter the heap keyed by
  their exact residual, so they leave it in exact residual order: the first face popped is
  the brute-force optimum and the first k are the k best (the exact phase). The region is
  described afterwards at a spatial resolution: nodes under the threshold that are small
  enough become one region cell each instead of being refined to their faces.

After a search, :func:`assemble` gathers what the localizer reports (frontier, per-link mass
bounds, cell points) in one pass, and :func:`refine_faces` fits single point contacts on the
best faces (the relaxed face fit, forces at its three corners, is a lower bound of them).

Faces are addressed globally: all bodies' faces concatenated, each body's in its tree order.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from touchloc.localize.nnls import nnls_inplace6, nnls_warm6

FACE_DEPTH = 1 << 30  # faces rank deeper than any node: equal keys pop faces first

# status of a branch-and-bound run
COMPLETE, TRUNCATED, BUDGET = 0, 1, 2


@njit(cache=True)
def body_maps(q, X_PJ, joint_type, axis_J, q_index, parent, child_of_joint, ancestors, roots,
              X_WB, A):
    """Body poses X_WB (nb, 4, 4) and maps A (nb, n, 6) at q (n,): ``tau = A[b] @ (f_B, m_B)``
    for a wrench in the body frame (N, N·m about the body origin). Same as
    ``kinematics.wrench_to_torque`` at the body roots."""
    L = X_PJ.shape[0]
    n = q.shape[0]
    X = np.empty((L, 4, 4))
    M = np.empty((4, 4))
    for i in range(L):
        T = X_PJ[i].copy()
        k = q_index[i]
        if k >= 0:
            for a in range(4):
                for b in range(4):
                    M[a, b] = 1.0 if a == b else 0.0
            if joint_type[i] == 1:
                x, y, z = axis_J[i, 0], axis_J[i, 1], axis_J[i, 2]
                s, c = np.sin(q[k]), np.cos(q[k])
                C = 1.0 - c
                M[0, 0] = c + x * x * C
                M[0, 1] = x * y * C - z * s
                M[0, 2] = x * z * C + y * s
                M[1, 0] = y * x * C + z * s
                M[1, 1] = c + y * y * C
                M[1, 2] = y * z * C - x * s
                M[2, 0] = z * x * C - y * s
                M[2, 1] = z * y * C + x * s
                M[2, 2] = c + z * z * C
            else:
                for a in range(3):
                    M[a, 3] = q[k] * axis_J[i, a]
            T = T @ M
        p = parent[i]
        if p < 0:
            X[i] = T
        else:
            X[i] = X[p] @ T
    for bi in range(roots.shape[0]):
        l = roots[bi]
        X_WB[bi] = X[l]
        for j in range(n):
            for e in range(6):
                A[bi, j, e] = 0.0
            if not ancestors[l, j]:
                continue
            c = child_of_joint[j]
            zw = np.zeros(3)
            for a in range(3):
                zw[a] = (X[c, a, 0] * axis_J[c, 0] + X[c, a, 1] * axis_J[c, 1]
                         + X[c, a, 2] * axis_J[c, 2])
            if joint_type[c] == 1:
                lv = np.zeros(3)
                for a in range(3):
                    lv[a] = X[l, a, 3] - X[c, a, 3]
                fr = np.array([zw[1] * lv[2] - zw[2] * lv[1], zw[2] * lv[0] - zw[0] * lv[2],
                               zw[0] * lv[1] - zw[1] * lv[0]])
                mr = zw
            else:
                fr = zw
                mr = np.zeros(3)
            for e in range(3):
                sf = 0.0
                sm = 0.0
                for a in range(3):
                    sf += X[l, a, e] * fr[a]
                    sm += X[l, a, e] * mr[a]
                A[bi, j, e] = sf
                A[bi, j, 3 + e] = sm


@njit(cache=True)
def reduce_bodies(A, Linv, tau, rtol, Mr, t, perp2, rank):
    """Whitened row-space reduction of every body: Mr (nb, 6, 6) (first rank rows used),
    t (nb, 6), perp2 (nb,) = ||τ⊥||², rank (nb,). Returns the whitened ||τ||²."""
    nb, n, _ = A.shape
    tw = Linv @ tau
    tt = 0.0
    for i in range(n):
        tt += tw[i] * tw[i]
    for b in range(nb):
        Aw = Linv @ A[b]
        U, S, Vt = np.linalg.svd(Aw, full_matrices=False)
        r = 0
        if S.shape[0] > 0 and S[0] > 0:
            for i in range(S.shape[0]):
                if S[i] > rtol * S[0]:
                    r += 1
        rank[b] = r
        proj = 0.0
        for i in range(6):
            t[b, i] = 0.0
            for e in range(6):
                Mr[b, i, e] = 0.0
        for i in range(r):
            s = 0.0
            for a in range(n):
                s += U[a, i] * tw[a]
            t[b, i] = s
            proj += s * s
            for e in range(6):
                Mr[b, i, e] = S[i] * Vt[i, e]
        perp2[b] = max(tt - proj, 0.0)
    return tt


@njit(cache=True)
def _face_cols(Mb, r, tri, dirs, nrm, kappa, An):
    """Columns (ncol, r) (stored as rows) of a face's problem, ordered as
    ``contact.point_generators`` (corner, edge, torsion sign); returns ncol."""
    m = dirs.shape[0]
    soft = kappa > 0.0
    S = 2 if soft else 1
    # column (j, e, s) = u_e + B_e v_j + s·κ·Mm n (see _node_cols)
    for i in range(r):
        tn = 0.0
        if soft:
            tn = kappa * (Mb[i, 3] * nrm[0] + Mb[i, 4] * nrm[1] + Mb[i, 5] * nrm[2])
        for e in range(m):
            dx, dy, dz = dirs[e, 0], dirs[e, 1], dirs[e, 2]
            u = Mb[i, 0] * dx + Mb[i, 1] * dy + Mb[i, 2] * dz
            b0 = Mb[i, 5] * dy - Mb[i, 4] * dz
            b1 = Mb[i, 3] * dz - Mb[i, 5] * dx
            b2 = Mb[i, 4] * dx - Mb[i, 3] * dy
            for j in range(3):
                v = u + b0 * tri[j, 0] + b1 * tri[j, 1] + b2 * tri[j, 2]
                col = (j * m + e) * S
                An[col, i] = v + tn
                if soft:
                    An[col + 1, i] = v - tn
    col = 3 * m * S
    return col


@njit(cache=True)
def _node_cols(Mb, r, corners, dirs, ndir, soft, An):
    """Columns of a node's bounding cone: 8 corners × ndir edges (+ ±pure moments for soft
    contacts, which contain every torsional moment); returns ncol."""
    # column (j, e) = Mf d_e + Mm (c_j × d_e) = u_e + B_e c_j with u_e = Mf d_e and
    # B_e = −Mm [d_e]×: per edge 6 + 18 numbers, per column 18 multiply-adds (not 42)
    for e in range(ndir):
        dx, dy, dz = dirs[e, 0], dirs[e, 1], dirs[e, 2]
        for i in range(r):
            u = Mb[i, 0] * dx + Mb[i, 1] * dy + Mb[i, 2] * dz
            b0 = Mb[i, 5] * dy - Mb[i, 4] * dz
            b1 = Mb[i, 3] * dz - Mb[i, 5] * dx
            b2 = Mb[i, 4] * dx - Mb[i, 3] * dy
            for j in range(8):
                An[j * ndir + e, i] = (u + b0 * corners[j, 0] + b1 * corners[j, 1]
                                       + b2 * corners[j, 2])
    col = 8 * ndir
    if soft:
        for a in range(3):
            for sg in range(2):
                for i in range(r):
                    An[col, i] = Mb[i, 3 + a] if sg == 0 else -Mb[i, 3 + a]
                col += 1
    return col


@njit(cache=True)
def _scratch(R, C):
    # At (C, R): generator columns stored as rows for the NNLS kernel
    return (np.zeros((C, R)), np.zeros(C), np.zeros(R), np.zeros(C),
            np.zeros(C, dtype=np.bool_), np.zeros(C, dtype=np.bool_),
            np.zeros(C, dtype=np.int64), np.zeros((C, C + R)), np.zeros(C), np.zeros(C))


@njit(cache=True)
def solve_face(Mr, t, perp2, rank, face_body, tri, dirs, nrm, kappa, g, x):
    """Residual (whitened, squared) of global face ``g``; its coefficients into x (ncol,)."""
    b = face_body[g]
    r = rank[b]
    An, norms, res, w, pas, blk, idx, Lm, y, z = _scratch(6, x.shape[0])
    ncol = _face_cols(Mr[b], 6, tri[g], dirs[g], nrm[g], kappa, An)
    if r == 0:
        for j in range(ncol):
            x[j] = 0.0
        return perp2[b]
    return nnls_inplace6(An, ncol, t[b], x, norms, res, w, pas, blk, idx, Lm, y,
                        z) + perp2[b]


@njit(cache=True)
def brute_force(Mr, t, perp2, rank, face_body, tri, dirs, nrm, kappa, r2):
    """Residuals r2 (F,) of every global face (whitened, squared, ||τ⊥||² included)."""
    F = tri.shape[0]
    m = dirs.shape[1]
    ncol = 3 * m * (2 if kappa > 0 else 1)
    An, norms, res, w, pas, blk, idx, Lm, y, z = _scratch(6, ncol)
    x = np.zeros(ncol)
    for g in range(F):
        b = face_body[g]
        r = rank[b]
        if r == 0:
            r2[g] = perp2[b]
            continue
        _face_cols(Mr[b], 6, tri[g], dirs[g], nrm[g], kappa, An)
        r2[g] = nnls_inplace6(An, ncol, t[b], x, norms, res, w, pas, blk, idx, Lm, y,
                             z) + perp2[b]


@njit(cache=True)
def _less(k1, d1, k2, d2):
    # smaller key first; equal keys: deeper first
    return k1 < k2 or (k1 == k2 and d1 > d2)


@njit(cache=True)
def _push(hk, hd, hi, size, key, dep, item):
    i = size
    hk[i] = key
    hd[i] = dep
    hi[i] = item
    while i > 0:
        p = (i - 1) >> 1
        if _less(hk[i], hd[i], hk[p], hd[p]):
            hk[i], hk[p] = hk[p], hk[i]
            hd[i], hd[p] = hd[p], hd[i]
            hi[i], hi[p] = hi[p], hi[i]
            i = p
        else:
            break
    return size + 1


@njit(cache=True)
def _pop(hk, hd, hi, size):
    size -= 1
    hk[0] = hk[size]
    hd[0] = hd[size]
    hi[0] = hi[size]
    i = 0
    while True:
        a = 2 * i + 1
        if a >= size:
            break
        b = a + 1
        c = a
        if b < size and _less(hk[b], hd[b], hk[a], hd[a]):
            c = b
        if _less(hk[c], hd[c], hk[i], hd[i]):
            hk[i], hk[c] = hk[c], hk[i]
            hd[i], hd[c] = hd[c], hd[i]
            hi[i], hi[c] = hi[c], hi[i]
            i = c
        else:
            break
    return size


@njit(cache=True)
def _node_key(Mr, t, perp2, rank, b, corners, ndirs, ndir, soft, quant, act, nact, An, x,
              norms, res, w, pas, blk, idx, Lm, y, z):
    """A node's bound, its NNLS part rounded *down* to a multiple of ``quant`` (> 0): still a
    lower bound, and nodes that all fit exactly (families of ties on links with few joints)
    get bit-equal keys, so that the deeper-first tie rule dives instead of sweeping the whole
    family level by level in the order of rounding noise.

    ``act[:nact]``: guessed passive columns (warm start, :func:`nnls.nnls_warm`),
    overwritten by the final ones. Returns (key, final nact)."""
    r = rank[b]
    if r == 0:
        return perp2[b], 0
    nc = _node_cols(Mr[b], 6, corners, ndirs, ndir, soft, An)
    v, k = nnls_warm6(An, nc, t[b], x, norms, res, w, pas, blk, idx, Lm, y, z, act, nact)
    # margin for a solve stopped short of the optimum by nearly dependent columns (≲ 1e-10
    # of ||t||² measured): a bound must never exceed the true projection distance
    tt = 0.0
    for i in range(r):
        tt += t[b, i] * t[b, i]
    v = max(v - 1e-9 * tt, 0.0)
    if quant > 0.0:
        v = np.floor(v / quant) * quant
    return v + perp2[b], k


@njit(cache=True)
def _nearest_corner(P, n, c):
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
def _closest_dir(D, n, d):
    # index of the row of D[:n] (n, 3) most aligned with direction d (3,)
    eb, sb = 0, -np.inf
    for e in range(n):
        s = D[e, 0] * d[0] + D[e, 1] * d[1] + D[e, 2] * d[2]
        if s > sb:
            sb, eb = s, e
    return eb


@njit(cache=True)
def _guess_node(pact, pk, pcorn, pdirs, pndir, ccorn, cdirs, cndir, out):
    """A child's warm start: each of the parent's passive columns (corner j, edge e) mapped
    to the child's column with the nearest corner and the closest edge; returns the count."""
    k = 0
    for i in range(pk):
        c = pact[i]
        if c < 8 * pndir:
            j, e = c // pndir, c % pndir
            col = (_nearest_corner(ccorn, 8, pcorn[j]) * cndir
                   + _closest_dir(cdirs, cndir, pdirs[e]))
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
def branch_and_bound(Mr, t, perp2, rank, roots, start, end, child, depth, corners, ndirs,
                     ndir, diag, face_body, tri, dirs, nrm, kappa, k_min, tie_cap, tie_rank,
                     region_thr, band_rel, want_region, region_res, max_region, region_solves,
                     hk, hd, hi, pool_face, pool_r2, pool_beta, emit, cells, cell_key, counters,
                     act, nact, family_solves):
    """Best-first branch and bound over the global node and face arrays, in two phases.

    roots (k,) root nodes to search (any subset of bodies); start/end (N,) global face ranges;
    child (N, 2) global node ids; diag (N,) bounding-box diagonals (m); hk/hd/hi heap scratch
    (keys, depths, items; capacity = heap budget); pool_face/pool_r2/pool_beta (P,), (P,),
    (P, ncol): every face evaluated; emit (E,) pool slots of faces popped.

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

    act (N, 6) / nact (N,) scratch: each solved node's final passive columns, the warm start
    of its children's solves (same optima, fewer Lawson–Hanson iterations).
    """
    m = dirs.shape[1]
    soft = kappa > 0.0
    ncol_face = 3 * m * (2 if soft else 1)
    ncol = max(ncol_face, 8 * ndirs.shape[1] + (6 if soft else 0))
    quant = 0.5 * band_rel
    family_best = 0
    An, norms, res, w, pas, blk, idx, Lm, y, z = _scratch(6, ncol)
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
        key, nact[nd] = _node_key(Mr, t, perp2, rank, b, corners[nd], ndirs[nd], ndir[nd],
                                  soft, quant, act[nd], 0, An, x, norms, res, w, pas, blk,
                                  idx, Lm, y, z)
        if rank[b] > 0:
            solves += 1
        size = _push(hk, hd, hi, size, key, depth[nd], nd)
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
        size = _pop(hk, hd, hi, size)
        if item < 0:
            slot = -item - 1
            if n_emit >= E:
                # more exact ties than the buffer holds: the rest stay unresolved
                size = _push(hk, hd, hi, size, key, FACE_DEPTH, item)
                status = TRUNCATED
                break
            emit[n_emit] = slot
            n_emit += 1
            if n_emit == 1:
                best = key
                solves_first = solves
                if rank[face_body[pool_face[slot]]] < tie_rank:
                    tie_cap = k_min
                    family_best = 1
            if key <= region_thr:
                n_region += 1
            continue
        nd = item
        if exact_done and diag[nd] <= region_res:
            # a small cell under the threshold: one region entry, not refined further
            if n_cells >= C:
                size = _push(hk, hd, hi, size, key, depth[nd], nd)
                status = TRUNCATED
                break
            cells[n_cells] = nd
            cell_key[n_cells] = key
            n_cells += 1
            continue
        # body of a node: that of its first face
        b = face_body[start[nd]]
        r = rank[b]
        expanded += 1
        c0 = child[nd, 0]
        if c0 < 0:
            if n_pool + (end[nd] - start[nd]) > P or size + (end[nd] - start[nd]) > H:
                status = BUDGET
                break
            for g in range(start[nd], end[nd]):
                if r == 0:
                    val = perp2[b]
                    for j in range(ncol_face):
                        pool_beta[n_pool, j] = 0.0
                else:
                    _face_cols(Mr[b], 6, tri[g], dirs[g], nrm[g], kappa, An)
                    # cold, as brute force: the same columns, the same bits
                    val = nnls_inplace6(An, ncol_face, t[b], pool_beta[n_pool], norms, res,
                                       w, pas, blk, idx, Lm, y, z) + perp2[b]
                    solves += 1
                pool_face[n_pool] = g
                pool_r2[n_pool] = val
                size = _push(hk, hd, hi, size, val, FACE_DEPTH, -(n_pool + 1))
                n_pool += 1
        else:
            if size + 2 > H:
                status = BUDGET
                break
            for c in range(2):
                ch = child[nd, c]
                ng = _guess_node(act[nd], nact[nd], corners[nd], ndirs[nd], ndir[nd],
                                 corners[ch], ndirs[ch], ndir[ch], act[ch])
                val, nact[ch] = _node_key(Mr, t, perp2, rank, b, corners[ch], ndirs[ch],
                                          ndir[ch], soft, quant, act[ch], ng, An, x, norms,
                                          res, w, pas, blk, idx, Lm, y, z)
                if r > 0:
                    solves += 1
                # a child's bound can only tighten its parent's: keep the larger (rounding)
                if val < key:
                    val = key
                size = _push(hk, hd, hi, size, val, depth[ch], ch)
    counters[0] = n_emit
    counters[1] = size
    counters[2] = expanded
    counters[3] = solves
    counters[4] = status
    counters[5] = n_cells
    counters[6] = n_region
    counters[7] = solves if solves_exact < 0 else solves_exact


@njit(cache=True)
def face_points(tri, nrm, dirs, kappa, face_body, rank, X, gs, beta, out_p, out_f, out_n):
    """World contact points, forces and normals (K, 3) of global faces ``gs`` (K,) with NNLS
    coefficients ``beta`` (K, ncol), bodies posed by X (nb, 4, 4): the fitted wrench's line
    of action met with the face plane where the body's map has rank 6, else the
    corner-weighted centre of pressure."""
    m = dirs.shape[1]
    soft = kappa > 0.0
    f = np.zeros(3)
    mo = np.zeros(3)
    cw = np.zeros(3)
    p = np.zeros(3)
    for k in range(gs.shape[0]):
        g = gs[k]
        b = face_body[g]
        n0, n1, n2 = nrm[g, 0], nrm[g, 1], nrm[g, 2]
        for a in range(3):
            f[a] = 0.0
            mo[a] = 0.0
            cw[a] = 0.0
        col = 0
        for j in range(3):
            vx, vy, vz = tri[g, j, 0], tri[g, j, 1], tri[g, j, 2]
            for e in range(m):
                dx, dy, dz = dirs[g, e, 0], dirs[g, e, 1], dirs[g, e, 2]
                mx = vy * dz - vz * dy
                my = vz * dx - vx * dz
                mz = vx * dy - vy * dx
                for sg in range(2 if soft else 1):
                    s = 0.0
                    if soft:
                        s = kappa if sg == 0 else -kappa
                    bb = beta[k, col]
                    f[0] += bb * dx
                    f[1] += bb * dy
                    f[2] += bb * dz
                    mo[0] += bb * (mx + s * n0)
                    mo[1] += bb * (my + s * n1)
                    mo[2] += bb * (mz + s * n2)
                    cw[j] += bb
                    col += 1
        sw = cw[0] + cw[1] + cw[2]
        for a in range(3):
            if sw > 0:
                p[a] = (cw[0] * tri[g, 0, a] + cw[1] * tri[g, 1, a] + cw[2] * tri[g, 2, a]) / sw
            else:
                p[a] = (tri[g, 0, a] + tri[g, 1, a] + tri[g, 2, a]) / 3.0
        if rank[b] >= 6:
            ff = f[0] * f[0] + f[1] * f[1] + f[2] * f[2]
            nf = n0 * f[0] + n1 * f[1] + n2 * f[2]
            if ff > 0 and abs(nf) > 1e-12 * np.sqrt(max(ff, 1e-300)):
                p0x = (f[1] * mo[2] - f[2] * mo[1]) / ff
                p0y = (f[2] * mo[0] - f[0] * mo[2]) / ff
                p0z = (f[0] * mo[1] - f[1] * mo[0]) / ff
                sl = (n0 * (tri[g, 0, 0] - p0x) + n1 * (tri[g, 0, 1] - p0y)
                      + n2 * (tri[g, 0, 2] - p0z)) / nf
                p[0] = p0x + sl * f[0]
                p[1] = p0y + sl * f[1]
                p[2] = p0z + sl * f[2]
        for a in range(3):
            sp = X[b, a, 3]
            sf = 0.0
            sn = 0.0
            for c in range(3):
                sp += X[b, a, c] * p[c]
                sf += X[b, a, c] * f[c]
                sn += X[b, a, c] * nrm[g, c]
            out_p[k, a] = sp
            out_f[k, a] = sf
            out_n[k, a] = sn


@njit(cache=True)
def node_bound(Mr, t, perp2, rank, b, corners, ndirs, ndir, soft):
    """Lower bound (whitened squared residual) of one node of body ``b``."""
    r = rank[b]
    if r == 0:
        return perp2[b]
    ncol = 8 * ndirs.shape[0] + 6
    An, norms, res, w, pas, blk, idx, Lm, y, z = _scratch(6, ncol)
    x = np.zeros(ncol)
    nc = _node_cols(Mr[b], 6, corners, ndirs, ndir, soft, An)
    return nnls_inplace6(An, nc, t[b], x, norms, res, w, pas, blk, idx, Lm, y, z) + perp2[b]


@njit(cache=True)
def point_residuals(Mr, t, perp2, rank, body, p_B, n_B, dirs, kappa, r2, beta):
    """Residuals r2 (P,) of single-point contacts at body-frame points p_B (P, 3) with outward
    normals n_B (P, 3) on bodies ``body`` (P,), cone edges dirs (P, m, 3); coefficients
    beta (P, m·s). The particle filter's measurement model."""
    P = p_B.shape[0]
    m = dirs.shape[1]
    soft = kappa > 0.0
    ncol = m * (2 if soft else 1)
    An, norms, res, w, pas, blk, idx, Lm, y, z = _scratch(6, ncol)
    for k in range(P):
        b = body[k]
        r = rank[b]
        if r == 0:
            r2[k] = perp2[b]
            for j in range(ncol):
                beta[k, j] = 0.0
            continue
        Ab = An
        col = 0
        vx, vy, vz = p_B[k, 0], p_B[k, 1], p_B[k, 2]
        for e in range(m):
            dx, dy, dz = dirs[k, e, 0], dirs[k, e, 1], dirs[k, e, 2]
            mx = vy * dz - vz * dy
            my = vz * dx - vx * dz
            mz = vx * dy - vy * dx
            for sg in range(2 if soft else 1):
                s = 0.0
                if soft:
                    s = kappa if sg == 0 else -kappa
                ax = mx + s * n_B[k, 0]
                ay = my + s * n_B[k, 1]
                az = mz + s * n_B[k, 2]
                Mb = Mr[b]
                for i in range(6):
                    Ab[col, i] = (Mb[i, 0] * dx + Mb[i, 1] * dy + Mb[i, 2] * dz
                                  + Mb[i, 3] * ax + Mb[i, 4] * ay + Mb[i, 5] * az)
                col += 1
        r2[k] = nnls_inplace6(Ab, ncol, t[b], beta[k], norms, res, w, pas, blk, idx, Lm,
                              y, z) + perp2[b]


@njit(cache=True)
def solve_faces(Mr, t, perp2, rank, face_body, tri, dirs, nrm, kappa, gs, r2, beta):
    """Residuals r2 (K,) and coefficients beta (K, ncol) of global faces ``gs`` (K,)."""
    ncol = beta.shape[1]
    An, norms, res, w, pas, blk, idx, Lm, y, z = _scratch(6, ncol)
    for k in range(gs.shape[0]):
        g = gs[k]
        b = face_body[g]
        r = rank[b]
        if r == 0:
            r2[k] = perp2[b]
            for j in range(ncol):
                beta[k, j] = 0.0
            continue
        _face_cols(Mr[b], 6, tri[g], dirs[g], nrm[g], kappa, An)
        r2[k] = nnls_inplace6(An, ncol, t[b], beta[k], norms, res, w, pas, blk, idx, Lm, y,
                             z) + perp2[b]


@njit(cache=True)
def assemble(hk, hitem, size, thr, want, pool_face, g, r2, n_in, best, cells, ckey, area,
             face_link, node_area, node_link, node_body, node_cen, start, end, X, nl):
    """What the localizer reports after :func:`branch_and_bound`, in one compiled pass.

    The frontier left in the heap (``hk``/``hitem``, ``size`` entries) under ``thr`` (when
    ``want``): pending faces (global ids, exact keys) and nodes (bounded keys). Per link
    (``nl`` links) the posterior mass bounds: lo (nl,) = Σ area·exp(−(r² − best)/2) over the
    emitted faces ``g[:n_in]`` and the pending faces, hi (nl,) = lo plus the same over the
    region cells ``cells`` (keys ``ckey``) and the pending nodes (their area, bound). Returns
    (lo, hi, pending faces, nodes = cells then pending nodes, faces under those nodes, world
    points (len(cells), 3) of the cells' area-weighted centroids)."""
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


@njit(cache=True)
def _gram2(u, v, r):
    """Normal equations of a 2-column least squares on 6-vectors: (u·u, u·v, v·v, r·u, r·v)."""
    uu = uv = vv = ru = rv = 0.0
    for i in range(6):
        uu += u[i] * u[i]
        uv += u[i] * v[i]
        vv += v[i] * v[i]
        ru += r[i] * u[i]
        rv += r[i] * v[i]
    return uu, uv, vv, ru, rv


@njit(cache=True)
def _tri_ls(a, g1, g2, l1, l2):
    """argmin over the triangle λ1, λ2 ≥ 0, λ1 + λ2 ≤ 1 of ||a + λ1 g1 + λ2 g2||² (6-vectors),
    never worse than the current (l1, l2). Returns (λ1, λ2)."""
    A11, A12, A22, b1, b2 = _gram2(g1, g2, a)
    # objective up to the constant ||a||²
    best1, best2 = l1, l2
    fb = 2 * (b1 * l1 + b2 * l2) + A11 * l1 * l1 + 2 * A12 * l1 * l2 + A22 * l2 * l2
    det = A11 * A22 - A12 * A12
    cand = np.empty((5, 2))
    nc = 0
    if det > 1e-14 * max(A11 * A22, 1e-300):
        u = (-b1 * A22 + b2 * A12) / det
        v = (-b2 * A11 + b1 * A12) / det
        if u >= 0 and v >= 0 and u + v <= 1:
            cand[nc, 0], cand[nc, 1] = u, v
            nc += 1
    if A11 > 0:
        cand[nc, 0], cand[nc, 1] = min(max(-b1 / A11, 0.0), 1.0), 0.0
        nc += 1
    if A22 > 0:
        cand[nc, 0], cand[nc, 1] = 0.0, min(max(-b2 / A22, 0.0), 1.0)
        nc += 1
    # edge λ1 + λ2 = 1: λ = (s, 1 − s)
    dd = A11 - 2 * A12 + A22
    if dd > 0:
        s = min(max(-(b1 - b2 + A12 - A22) / dd, 0.0), 1.0)
        cand[nc, 0], cand[nc, 1] = s, 1.0 - s
        nc += 1
    for k in range(nc):
        u, v = cand[k, 0], cand[k, 1]
        f = 2 * (b1 * u + b2 * v) + A11 * u * u + 2 * A12 * u * v + A22 * v * v
        if f < fb:
            fb, best1, best2 = f, u, v
    return best1, best2


@njit(cache=True)
def _point_fit(Mb, tb, T, l1, l2, D, tn, soft, m, An, x, norms, res, w, pas, blk, idx, Lm,
               y, z, act, nact):
    """NNLS of one point contact at p = T0 + l1 (T1 − T0) + l2 (T2 − T0) with cone edges D
    (m, 3) (± torsion ``tn`` = κ·Mm n when soft), warm-started from the passive columns
    ``act[:nact]`` (a nearby point's; overwritten by the final ones); returns the squared
    residual (res holds tb − A x, An the unit columns, x the coefficients) and the count of
    final passive columns."""
    S = 2 if soft else 1
    px = T[0, 0] + l1 * (T[1, 0] - T[0, 0]) + l2 * (T[2, 0] - T[0, 0])
    py = T[0, 1] + l1 * (T[1, 1] - T[0, 1]) + l2 * (T[2, 1] - T[0, 1])
    pz = T[0, 2] + l1 * (T[1, 2] - T[0, 2]) + l2 * (T[2, 2] - T[0, 2])
    for e in range(m):
        dx, dy, dz = D[e, 0], D[e, 1], D[e, 2]
        mx = py * dz - pz * dy
        my = pz * dx - px * dz
        mz = px * dy - py * dx
        for i in range(6):
            v = (Mb[i, 0] * dx + Mb[i, 1] * dy + Mb[i, 2] * dz
                 + Mb[i, 3] * mx + Mb[i, 4] * my + Mb[i, 5] * mz)
            An[e * S, i] = v + tn[i]
            if soft:
                An[e * S + 1, i] = v - tn[i]
    return nnls_warm6(An, m * S, tb, x, norms, res, w, pas, blk, idx, Lm, y, z, act, nact)


@njit(cache=True)
def _clamp_tri(l1, l2):
    # the barycentric pair moved into the triangle λ1, λ2 ≥ 0, λ1 + λ2 ≤ 1
    l1 = max(l1, 0.0)
    l2 = max(l2, 0.0)
    s = l1 + l2
    if s > 1.0:
        l1 /= s
        l2 /= s
    return l1, l2


@njit(cache=True)
def _accept(An, x, xb, nc, Q, tact, act, nt):
    """Keep the fit just made: its coefficients into xb, its active set (tact, nt entries)
    into act; returns the size of its active basis (rows of Q)."""
    for c in range(nc):
        xb[c] = x[c]
    for c in range(nt):
        act[c] = tact[c]
    return _active_basis(An, x, nc, Q)


@njit(cache=True)
def _active_basis(An, x, nc, Q):
    """Orthonormal basis (rows of Q) of the unit columns An[c] with x[c] > 0; returns its
    size."""
    nq = 0
    for c in range(nc):
        if x[c] > 0.0 and nq < 6:
            for i in range(6):
                Q[nq, i] = An[c, i]
            for q in range(nq):
                d = 0.0
                for i in range(6):
                    d += Q[q, i] * Q[nq, i]
                for i in range(6):
                    Q[nq, i] -= d * Q[q, i]
            nn = 0.0
            for i in range(6):
                nn += Q[nq, i] * Q[nq, i]
            if nn > 1e-20:
                nn = 1.0 / np.sqrt(nn)
                for i in range(6):
                    Q[nq, i] *= nn
                nq += 1
    return nq


@njit(cache=True)
def refine_faces(Mr, t, perp2, rank, face_body, tri, dirs, nrm, kappa, gs, beta, iters, tol,
                 r2, p_B, f_B, lower, margin, done):
    """Single point contacts on faces ``gs`` (K,): the best fit of one force f in the face's
    linearized cone (edges ``dirs[g]``) at one point p of the triangle (not the face's
    relaxation, which spreads forces over its three corners and so also fits wrenches no
    single contact makes: torsion about the normal up to ~ μ·|f|·size; 0.1–1 N·m on Panda's
    5–10 cm visual faces), ``min ||M (f, p × f) − t||²``.

    From the best of the point where the relaxed fit's line of action meets the face (rank-6
    bodies; ``beta`` (K, ncol): the face's relaxed coefficients), its centre of pressure,
    the centroid and the vertices, Gauss–Newton on the point's
    barycentric coordinates with the force eliminated (variable projection: NNLS over the
    cone edges at each trial point, the step
    from the residual's derivative along the face projected off the active edges' span),
    halved once if it does not improve, else an exact least-squares step of the point at
    fixed force; at most ``iters`` rounds, stopping when a round gains less than ``tol``
    (whitened, squared), nothing improves, or the fit is within ``tol`` of the face's relaxed
    residual (``lower``, below which it cannot go). A local method (the fit is bilinear in p and f):
    it may stop above the face's best point, by more where the fit is poor anyway. Fills
    r2 (K,) (whitened, ||τ⊥||² included; the relaxed residual bounds it from below, up to
    rounding), p_B (K, 3) and f_B (K, 3) in the body frame.

    ``lower`` (K,): the faces' relaxed residuals, non-decreasing, lower bounds of their
    single-point fits. A face whose bound exceeds the best fit among the faces of smaller
    bounds by more than ``margin`` cannot come within ``margin`` of the best and is skipped
    (done[k] False, r2[k] its bound, p_B/f_B zero). Faces of equal bounds are decided
    together, so the faces refined do not depend on their order (the two searches order
    exact ties differently)."""
    m = dirs.shape[1]
    soft = kappa > 0.0
    S = 2 if soft else 1
    nc = m * S
    An, norms, res, w, pas, blk, idx, Lm, y, z = _scratch(6, nc)
    x = np.zeros(nc)
    xb = np.zeros(nc)
    a = np.zeros(6)
    g1 = np.zeros(6)
    g2 = np.zeros(6)
    rv = np.zeros(6)
    Q = np.zeros((6, 6))
    tn = np.zeros(6)
    act = np.zeros(max(nc, 6), dtype=np.int64)
    tact = np.zeros(max(nc, 6), dtype=np.int64)
    nact = 0
    best_fit = np.inf
    group_best = np.inf  # best fit before the current group of equal bounds
    for k in range(gs.shape[0]):
        g = gs[k]
        b = face_body[g]
        T = tri[g]
        D = dirs[g]
        Mb = Mr[b]
        tb = t[b]
        if k == 0 or lower[k] != lower[k - 1]:
            group_best = best_fit
        if lower[k] > group_best + margin:
            done[k] = False
            r2[k] = lower[k]
            for i in range(3):
                p_B[k, i] = 0.0
                f_B[k, i] = 0.0
            continue
        done[k] = True
        # start: the relaxed fit's centre of pressure, as barycentric (λ1, λ2)
        cw = np.zeros(3)
        for j in range(3):
            for c in range(nc):
                cw[j] += beta[k, j * nc + c]
        sw = cw[0] + cw[1] + cw[2]
        l1, l2 = (cw[1] / sw, cw[2] / sw) if sw > 0 else (1.0 / 3.0, 1.0 / 3.0)
        if rank[b] == 0:
            r2[k] = perp2[b]
            best_fit = min(best_fit, r2[k])
            for i in range(3):
                p_B[k, i] = T[0, i] + l1 * (T[1, i] - T[0, i]) + l2 * (T[2, i] - T[0, i])
                f_B[k, i] = 0.0
            continue
        for i in range(6):
            tn[i] = 0.0
            if soft:
                tn[i] = kappa * (Mb[i, 3] * nrm[g, 0] + Mb[i, 4] * nrm[g, 1]
                                 + Mb[i, 5] * nrm[g, 2])
        # where the relaxed fit's line of action meets the face's plane (bodies of rank 6:
        # exact for an exact fit), clamped into the triangle
        a1, a2 = l1, l2
        if rank[b] >= 6:
            fx = fy = fz = mx = my = mz = 0.0
            for j in range(3):
                vx, vy, vz = T[j, 0], T[j, 1], T[j, 2]
                for e in range(m):
                    dx, dy, dz = D[e, 0], D[e, 1], D[e, 2]
                    for sg in range(S):
                        bb = beta[k, (j * m + e) * S + sg]
                        fx += bb * dx
                        fy += bb * dy
                        fz += bb * dz
                        mx += bb * (vy * dz - vz * dy)
                        my += bb * (vz * dx - vx * dz)
                        mz += bb * (vx * dy - vy * dx)
            ff = fx * fx + fy * fy + fz * fz
            n0, n1, n2 = nrm[g, 0], nrm[g, 1], nrm[g, 2]
            nf = n0 * fx + n1 * fy + n2 * fz
            if ff > 0 and abs(nf) > 1e-12 * np.sqrt(ff):
                p0x = (fy * mz - fz * my) / ff
                p0y = (fz * mx - fx * mz) / ff
                p0z = (fx * my - fy * mx) / ff
                sl = (n0 * (T[0, 0] - p0x) + n1 * (T[0, 1] - p0y) + n2 * (T[0, 2] - p0z)) / nf
                qx = p0x + sl * fx - T[0, 0]
                qy = p0y + sl * fy - T[0, 1]
                qz = p0z + sl * fz - T[0, 2]
                u1x, u1y, u1z = T[1, 0] - T[0, 0], T[1, 1] - T[0, 1], T[1, 2] - T[0, 2]
                u2x, u2y, u2z = T[2, 0] - T[0, 0], T[2, 1] - T[0, 1], T[2, 2] - T[0, 2]
                G11 = u1x * u1x + u1y * u1y + u1z * u1z
                G12 = u1x * u2x + u1y * u2y + u1z * u2z
                G22 = u2x * u2x + u2y * u2y + u2z * u2z
                h1 = u1x * qx + u1y * qy + u1z * qz
                h2 = u2x * qx + u2y * qy + u2z * qz
                dg = G11 * G22 - G12 * G12
                if dg > 0:
                    a1, a2 = _clamp_tri((h1 * G22 - h2 * G12) / dg, (h2 * G11 - h1 * G12) / dg)
        # start from the best of that point, the centre of pressure, the centroid and the
        # vertices
        # (a fit reaching the relaxed bound is the face's best: stop there)
        floor = lower[k] - perp2[b] + tol
        cur = np.inf
        s1, s2 = a1, a2
        for si in range(6):
            if cur <= floor:
                break
            if si == 1:
                s1, s2 = l1, l2
            elif si == 2:
                s1, s2 = 1.0 / 3.0, 1.0 / 3.0
            elif si >= 3:
                s1, s2 = (1.0 if si == 4 else 0.0), (1.0 if si == 5 else 0.0)
            v, nt = _point_fit(Mb, tb, T, s1, s2, D, tn, soft, m, An, x, norms, res, w, pas,
                               blk, idx, Lm, y, z, tact, 0)
            if v < cur:
                cur, l1, l2 = v, s1, s2
                for c in range(nc):
                    xb[c] = x[c]
                nq = _active_basis(An, x, nc, Q)
                nact = nt
                for c in range(nt):
                    act[c] = tact[c]
        e1x, e1y, e1z = T[1, 0] - T[0, 0], T[1, 1] - T[0, 1], T[1, 2] - T[0, 2]
        e2x, e2y, e2z = T[2, 0] - T[0, 0], T[2, 1] - T[0, 1], T[2, 2] - T[0, 2]
        for _ in range(iters):
            if cur <= floor:
                break
            # at the current point: fitted force, residual r = A x − t, and the residual's
            # derivatives along the face at that force (g1, g2); a: r at λ = 0, same force
            fx = fy = fz = tw = 0.0
            for e in range(m):
                be = xb[e * S]
                if soft:
                    be += xb[e * S + 1]
                    tw += kappa * (xb[e * S] - xb[e * S + 1])
                fx += be * D[e, 0]
                fy += be * D[e, 1]
                fz += be * D[e, 2]
            for i in range(6):
                c0 = Mb[i, 5] * fy - Mb[i, 4] * fz
                c1 = Mb[i, 3] * fz - Mb[i, 5] * fx
                c2 = Mb[i, 4] * fx - Mb[i, 3] * fy
                s = Mb[i, 0] * fx + Mb[i, 1] * fy + Mb[i, 2] * fz - tb[i]
                if soft:
                    s += tw * (Mb[i, 3] * nrm[g, 0] + Mb[i, 4] * nrm[g, 1]
                               + Mb[i, 5] * nrm[g, 2])
                a[i] = s + c0 * T[0, 0] + c1 * T[0, 1] + c2 * T[0, 2]
                g1[i] = c0 * e1x + c1 * e1y + c2 * e1z
                g2[i] = c0 * e2x + c1 * e2y + c2 * e2z
                rv[i] = a[i] + l1 * g1[i] + l2 * g2[i]
            # variable projection: g1, g2 off the span of the active edges' columns at p
            # (the force follows the point)
            h1 = g1.copy()
            h2 = g2.copy()
            for q in range(nq):
                d1 = d2 = 0.0
                for i in range(6):
                    d1 += Q[q, i] * h1[i]
                    d2 += Q[q, i] * h2[i]
                for i in range(6):
                    h1[i] -= d1 * Q[q, i]
                    h2[i] -= d2 * Q[q, i]
            H11, H12, H22, q1, q2 = _gram2(h1, h2, rv)
            det = H11 * H22 - H12 * H12
            prev = cur
            moved = False
            if det > 1e-14 * max(H11 * H22, 1e-300):
                d1 = -(q1 * H22 - q2 * H12) / det
                d2 = -(q2 * H11 - q1 * H12) / det
                step = 1.0
                for _h in range(2):
                    n1, n2 = _clamp_tri(l1 + step * d1, l2 + step * d2)
                    for c in range(nact):
                        tact[c] = act[c]
                    v, nt = _point_fit(Mb, tb, T, n1, n2, D, tn, soft, m, An, x, norms, res,
                                       w, pas, blk, idx, Lm, y, z, tact, nact)
                    if v < cur:
                        cur, l1, l2, moved = v, n1, n2, True
                        nq = _accept(An, x, xb, nc, Q, tact, act, nt)
                        nact = nt
                        break
                    step *= 0.5
            if not moved:
                # the point's exact least squares over the triangle at the fitted force
                n1, n2 = _tri_ls(a, g1, g2, l1, l2)
                for c in range(nact):
                    tact[c] = act[c]
                v, nt = _point_fit(Mb, tb, T, n1, n2, D, tn, soft, m, An, x, norms, res, w,
                                   pas, blk, idx, Lm, y, z, tact, nact)
                if v < cur:
                    cur, l1, l2, moved = v, n1, n2, True
                    nq = _accept(An, x, xb, nc, Q, tact, act, nt)
                    nact = nt
            if not moved or prev - cur <= tol:
                break
        r2[k] = max(cur + perp2[b], lower[k])
        best_fit = min(best_fit, r2[k])
        fx = fy = fz = 0.0
        for e in range(m):
            be = xb[e * S]
            if soft:
                be += xb[e * S + 1]
            fx += be * D[e, 0]
            fy += be * D[e, 1]
            fz += be * D[e, 2]
        f_B[k, 0], f_B[k, 1], f_B[k, 2] = fx, fy, fz
        for i in range(3):
            p_B[k, i] = T[0, i] + l1 * (T[1, i] - T[0, i]) + l2 * (T[2, i] - T[0, i])
