"""Compiled fits of the fused objective: one contact fixed on a face, seen in S samples.

A contact that persists while the arm moves is seen at several configurations q_s, each
with its own force f_s (its magnitude and direction change as the arm presses or backs off).
Fixed on one face, the samples' fits are independent given the face, so the face's fused
residual is the sum of its samples' residuals, relaxed (:func:`fused_solve_faces`, what the
fused search certifies, :func:`bnb.fused_branch_and_bound`) or at one point of the face
shared by every sample (:func:`fused_refine`). docs/DESIGN.md §3.15.

Every kernel reads the searched faces of one :class:`~touchloc.localize.columns.Problem` and
the samples' reduced maps from a :class:`~touchloc.localize.bnb.Samples` stack (S, nb, ...).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from touchloc.localize.columns import face_cols, nnls_scratch
from touchloc.localize.nnls import nnls_inplace6
from touchloc.localize.refine import _active_basis, _clamp_tri, _gram2, _point_fit

# barycentric starts of the shared-point search: the centroid, the inner points of the
# third-grid, the edges' midpoints, the vertices (a cone-bounded family may end at one)
_STARTS = np.array([[1 / 3, 1 / 3], [2 / 3, 1 / 6], [1 / 6, 2 / 3], [1 / 6, 1 / 6],
                    [0.5, 0.0], [0.0, 0.5], [0.5, 0.5], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
# pattern-search moves in barycentric coordinates (along both edges and the third)
_MOVES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [1.0, -1.0],
                   [-1.0, 1.0]])


@njit(cache=True)
def fused_brute_force(P, sm, live, r2):
    """Fused relaxed residuals r2 (F,) of every global face of :class:`Problem` ``P``: the sum
    over the samples ``sm`` in slots ``live`` (S,) (oldest first) of each one's (whitened,
    squared, ||τ⊥||² included), added in that order."""
    Mr, t, perp2, rank = sm.Mr, sm.t, sm.perp2, sm.rank
    face_body, tri, dirs, nrm, kappa = P.face_body, P.tri, P.dirs, P.nrm, P.kappa
    F = tri.shape[0]
    S = live.shape[0]
    m = dirs.shape[1]
    ncol = 3 * m * (2 if kappa > 0 else 1)
    An, norms, res, w, pas, blk, idx, Lm, y, z = nnls_scratch(6, ncol)
    x = np.zeros(ncol)
    for g in range(F):
        b = face_body[g]
        val = 0.0
        for i in range(S):
            s = live[i]
            if rank[s, b] == 0:
                val += perp2[s, b]
                continue
            face_cols(Mr[s, b], 6, tri[g], dirs[g], nrm[g], kappa, An)
            val += nnls_inplace6(An, ncol, t[s, b], x, norms, res, w, pas, blk, idx, Lm, y,
                                 z) + perp2[s, b]
        r2[g] = val


@njit(cache=True)
def fused_solve_faces(P, sm, live, gs, r2, beta, r2s):
    """Fused relaxed residuals r2 (K,) of global faces ``gs`` (K,) over the samples in slots
    ``live`` (S,), each sample's r2s (K, S), and the last sample's coefficients beta
    (K, ncol) (the points reported are the last sample's)."""
    Mr, t, perp2, rank = sm.Mr, sm.t, sm.perp2, sm.rank
    face_body, tri, dirs, nrm, kappa = P.face_body, P.tri, P.dirs, P.nrm, P.kappa
    S = live.shape[0]
    ncol = beta.shape[1]
    An, norms, res, w, pas, blk, idx, Lm, y, z = nnls_scratch(6, ncol)
    x = np.zeros(ncol)
    for k in range(gs.shape[0]):
        g = gs[k]
        b = face_body[g]
        val = 0.0
        for i in range(S):
            s = live[i]
            xs = beta[k] if i == S - 1 else x
            if rank[s, b] == 0:
                v = perp2[s, b]
                for j in range(ncol):
                    xs[j] = 0.0
            else:
                face_cols(Mr[s, b], 6, tri[g], dirs[g], nrm[g], kappa, An)
                v = nnls_inplace6(An, ncol, t[s, b], xs, norms, res, w, pas, blk, idx, Lm, y,
                                  z) + perp2[s, b]
            r2s[k, i] = v
            val += v
        r2[k] = val


@njit(cache=True)
def _torsion(Mb, n, kappa, tn):
    """The soft contact's torsion column κ·M_m n (6,) of a reduced map ``Mb`` (6, 6) about the
    normal ``n`` (3,) into ``tn``; zeros without torsion (``kappa`` 0)."""
    for r in range(6):
        tn[r] = 0.0
        if kappa > 0.0:
            tn[r] = kappa * (Mb[r, 3] * n[0] + Mb[r, 4] * n[1] + Mb[r, 5] * n[2])


@njit(cache=True)
def _shared_point(sm, live, b, g, T, D, nrm, kappa, l1, l2, tn, An, x, norms, res, w, pas,
                  blk, idx, Lm, y, z, act, nact):
    # Σ over samples of the single-point fit at barycentric (l1, l2) of face g on body b,
    # each sample's NNLS warm-started from its passive columns act[i, :nact[i]] (updated)
    m = D.shape[0]
    soft = kappa > 0.0
    val = 0.0
    for i in range(live.shape[0]):
        s = live[i]
        if sm.rank[s, b] == 0:
            val += sm.perp2[s, b]
            continue
        Mb = sm.Mr[s, b]
        _torsion(Mb, nrm[g], kappa, tn)
        v, nact[i] = _point_fit(Mb, sm.t[s, b], T, l1, l2, D, tn, soft, m, An, x, norms, res,
                                w, pas, blk, idx, Lm, y, z, act[i], nact[i])
        val += v + sm.perp2[s, b]
    return val


@njit(cache=True)
def _shared_step(sm, live, b, g, T, D, nrm, kappa, l1, l2, tn, An, x, norms, res, w, pas,
                 blk, idx, Lm, y, z, act, nact, Q, a, g1, g2, rv, h1, h2):
    """At barycentric (l1, l2): the fused single-point fit (as :func:`_shared_point`) and its
    Gauss–Newton step (d1, d2) on the point, each sample's force eliminated (variable
    projection: each sample's residual derivative along the face at its fitted force,
    projected off its active edges' span, the normal equations summed over samples; as
    :func:`refine.refine_faces` for one). Returns (value, d1, d2, ok)."""
    m = D.shape[0]
    soft = kappa > 0.0
    S2 = 2 if soft else 1
    nc = m * S2
    e1x, e1y, e1z = T[1, 0] - T[0, 0], T[1, 1] - T[0, 1], T[1, 2] - T[0, 2]
    e2x, e2y, e2z = T[2, 0] - T[0, 0], T[2, 1] - T[0, 1], T[2, 2] - T[0, 2]
    val = 0.0
    H11 = H12 = H22 = q1 = q2 = 0.0
    for i in range(live.shape[0]):
        s = live[i]
        if sm.rank[s, b] == 0:
            val += sm.perp2[s, b]
            continue
        Mb = sm.Mr[s, b]
        tb = sm.t[s, b]
        _torsion(Mb, nrm[g], kappa, tn)
        v, nact[i] = _point_fit(Mb, tb, T, l1, l2, D, tn, soft, m, An, x, norms, res, w, pas,
                                blk, idx, Lm, y, z, act[i], nact[i])
        val += v + sm.perp2[s, b]
        nq = _active_basis(An, x, nc, Q)
        fx = fy = fz = tw = 0.0
        for e in range(m):
            be = x[e * S2]
            if soft:
                be += x[e * S2 + 1]
                tw += kappa * (x[e * S2] - x[e * S2 + 1])
            fx += be * D[e, 0]
            fy += be * D[e, 1]
            fz += be * D[e, 2]
        for r in range(6):
            c0 = Mb[r, 5] * fy - Mb[r, 4] * fz
            c1 = Mb[r, 3] * fz - Mb[r, 5] * fx
            c2 = Mb[r, 4] * fx - Mb[r, 3] * fy
            u = Mb[r, 0] * fx + Mb[r, 1] * fy + Mb[r, 2] * fz - tb[r]
            if soft:
                u += tw * (Mb[r, 3] * nrm[g, 0] + Mb[r, 4] * nrm[g, 1] + Mb[r, 5] * nrm[g, 2])
            a[r] = u + c0 * T[0, 0] + c1 * T[0, 1] + c2 * T[0, 2]
            g1[r] = c0 * e1x + c1 * e1y + c2 * e1z
            g2[r] = c0 * e2x + c1 * e2y + c2 * e2z
            rv[r] = a[r] + l1 * g1[r] + l2 * g2[r]
            h1[r] = g1[r]
            h2[r] = g2[r]
        for qq in range(nq):
            d1 = d2 = 0.0
            for r in range(6):
                d1 += Q[qq, r] * h1[r]
                d2 += Q[qq, r] * h2[r]
            for r in range(6):
                h1[r] -= d1 * Q[qq, r]
                h2[r] -= d2 * Q[qq, r]
        A11, A12, A22, b1, b2 = _gram2(h1, h2, rv)
        H11 += A11
        H12 += A12
        H22 += A22
        q1 += b1
        q2 += b2
    det = H11 * H22 - H12 * H12
    if not det > 1e-14 * max(H11 * H22, 1e-300):
        return val, 0.0, 0.0, False
    return val, -(q1 * H22 - q2 * H12) / det, -(q2 * H11 - q1 * H12) / det, True


@njit(cache=True)
def fused_refine(P, sm, live, gs, lower, margin, min_step, iters, polish, r2, p_B, f_B,
                 done):
    """One point contact fixed on each face ``gs`` (K,), seen by every sample with its own
    force: ``min over p of Σ_s min over f_s in the cone of ||M_s (f_s, p × f_s) − t_s||²``.

    The shared point is searched on the triangle's barycentric coordinates: from the best of
    ten starts (the centroid, a third-grid's inner points, the edges' midpoints, the
    vertices), then Gauss–Newton steps
    (:func:`_shared_step`, halved once when they do not improve, at most ``iters``); then,
    for the faces that may be best (within ``polish`` of the best fit, whitened), a pattern
    search along the three edge directions from a small step, halved when no move improves,
    down to ``min_step`` (barycentric). A face stops early once its fit reaches its fused
    relaxed residual (``lower`` (K,), non-decreasing, below which it cannot go) within
    ``margin``. Faces are skipped as in
    :func:`refine.refine_faces` (``margin``: a face whose bound exceeds the best fit among the
    faces of smaller bounds by more cannot come within it; done[k] False, r2[k] its bound).
    A function of the samples alone (not of earlier calls, nor of the faces' order), so that
    both searches, refining the same faces, answer alike. Fills r2 (K,), p_B (K, 3) body
    frame, f_B (K, 3) the last sample's force at the point."""
    tri, dirs, nrm, kappa, face_body = P.tri, P.dirs, P.nrm, P.kappa, P.face_body
    m = dirs.shape[1]
    soft = kappa > 0.0
    nc = m * (2 if soft else 1)
    An, norms, res, w, pas, blk, idx, Lm, y, z = nnls_scratch(6, nc)
    x = np.zeros(nc)
    tn = np.zeros(6)
    S = live.shape[0]
    act = np.zeros((S, max(nc, 6)), dtype=np.int64)
    nact = np.zeros(S, dtype=np.int64)
    Q = np.zeros((6, 6))
    a, g1, g2, rv, h1, h2 = (np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6),
                             np.zeros(6))
    bary = np.zeros((gs.shape[0], 2))
    best_fit = np.inf
    group_best = np.inf
    for k in range(gs.shape[0]):
        g = gs[k]
        b = face_body[g]
        T = tri[g]
        D = dirs[g]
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
        # warm starts within one face only: the faces refined do not depend on their order
        nact[:] = 0
        floor = lower[k] + margin
        cur = np.inf
        l1 = l2 = 1.0 / 3.0
        for si in range(_STARTS.shape[0]):
            v = _shared_point(sm, live, b, g, T, D, nrm, kappa, _STARTS[si, 0], _STARTS[si, 1],
                              tn, An, x, norms, res, w, pas, blk, idx, Lm, y, z, act, nact)
            if v < cur:
                cur, l1, l2 = v, _STARTS[si, 0], _STARTS[si, 1]
        for _ in range(iters):
            if cur <= floor:
                break
            v, d1, d2, ok = _shared_step(sm, live, b, g, T, D, nrm, kappa, l1, l2, tn, An, x,
                                         norms, res, w, pas, blk, idx, Lm, y, z, act, nact, Q,
                                         a, g1, g2, rv, h1, h2)
            if not ok:
                break
            moved = False
            step = 1.0
            for _h in range(2):
                n1, n2 = _clamp_tri(l1 + step * d1, l2 + step * d2)
                v = _shared_point(sm, live, b, g, T, D, nrm, kappa, n1, n2, tn, An, x, norms,
                                  res, w, pas, blk, idx, Lm, y, z, act, nact)
                if v < cur:
                    gain = cur - v
                    cur, l1, l2, moved = v, n1, n2, True
                    break
                step *= 0.5
            if not moved or gain <= margin:
                break
        r2[k] = max(cur, lower[k])
        best_fit = min(best_fit, r2[k])
        bary[k, 0], bary[k, 1] = l1, l2
    # polish the faces that may be best: a pattern search from a small step
    for k in range(gs.shape[0]):
        if not done[k] or r2[k] > best_fit + polish:
            continue
        g = gs[k]
        b = face_body[g]
        T = tri[g]
        D = dirs[g]
        l1, l2 = bary[k, 0], bary[k, 1]
        cur = r2[k]
        floor = lower[k] + margin
        nact[:] = 0
        h = 1.0 / 48.0
        evals = 0
        while h >= min_step and cur > floor and evals < 40 * _MOVES.shape[0]:
            moved = False
            for mi in range(_MOVES.shape[0]):
                n1, n2 = _clamp_tri(l1 + h * _MOVES[mi, 0], l2 + h * _MOVES[mi, 1])
                if n1 == l1 and n2 == l2:
                    continue
                v = _shared_point(sm, live, b, g, T, D, nrm, kappa, n1, n2, tn, An, x, norms, res,
                                  w, pas, blk, idx, Lm, y, z, act, nact)
                evals += 1
                if v < cur:
                    cur, l1, l2, moved = v, n1, n2, True
                    break
            if not moved:
                h *= 0.5
        r2[k] = max(cur, lower[k])
        bary[k, 0], bary[k, 1] = l1, l2
    # the points, and the last sample's force at each
    s = live[S - 1]
    for k in range(gs.shape[0]):
        if not done[k]:
            continue
        g = gs[k]
        b = face_body[g]
        T = tri[g]
        D = dirs[g]
        l1, l2 = bary[k, 0], bary[k, 1]
        for i in range(3):
            p_B[k, i] = T[0, i] + l1 * (T[1, i] - T[0, i]) + l2 * (T[2, i] - T[0, i])
            f_B[k, i] = 0.0
        if sm.rank[s, b] > 0:
            Mb = sm.Mr[s, b]
            _torsion(Mb, nrm[g], kappa, tn)
            _point_fit(Mb, sm.t[s, b], T, l1, l2, D, tn, soft, m, An, x, norms, res, w, pas,
                       blk, idx, Lm, y, z, act[S - 1], 0)
            step = 2 if soft else 1
            for e in range(m):
                be = x[e * step]
                if soft:
                    be += x[e * step + 1]
                for i in range(3):
                    f_B[k, i] += be * D[e, i]
