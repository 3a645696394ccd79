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
from touchloc.localize.refine import _clamp_tri, _point_fit

# barycentric starts of the shared-point search: the centroid, the vertices, the edges'
# midpoints and the inner points of the third-grid
_STARTS = np.array([[1 / 3, 1 / 3], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.5, 0.0],
                    [0.0, 0.5], [0.5, 0.5], [2 / 3, 1 / 6], [1 / 6, 2 / 3], [1 / 6, 1 / 6]])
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
        for r in range(6):
            tn[r] = 0.0
            if soft:
                tn[r] = kappa * (Mb[r, 3] * nrm[g, 0] + Mb[r, 4] * nrm[g, 1]
                                 + Mb[r, 5] * nrm[g, 2])
        v, nact[i] = _point_fit(Mb, sm.t[s, b], T, l1, l2, D, tn, soft, m, An, x, norms, res,
                                w, pas, blk, idx, Lm, y, z, act[i], nact[i])
        val += v + sm.perp2[s, b]
    return val


@njit(cache=True)
def fused_refine(P, sm, live, gs, lower, margin, min_step, r2, p_B, f_B, done):
    """One point contact fixed on each face ``gs`` (K,), seen by every sample with its own
    force: ``min over p of Σ_s min over f_s in the cone of ||M_s (f_s, p × f_s) − t_s||²``.

    The shared point is searched on the triangle's barycentric coordinates: from the best of
    ten starts (centroid, vertices, edge midpoints, a third-grid), a pattern search along
    the three edge directions, its step halved when
    no move improves, down to ``min_step`` (barycentric), stopping early once the fit reaches
    the face's fused relaxed residual (``lower`` (K,), non-decreasing, below which it cannot
    go). Faces are skipped as in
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
        h = 1.0 / 6.0
        for si in range(_STARTS.shape[0]):
            v = _shared_point(sm, live, b, g, T, D, nrm, kappa, _STARTS[si, 0], _STARTS[si, 1],
                              tn, An, x, norms, res, w, pas, blk, idx, Lm, y, z, act, nact)
            if v < cur:
                cur, l1, l2 = v, _STARTS[si, 0], _STARTS[si, 1]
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
        best_fit = min(best_fit, r2[k])
        for i in range(3):
            p_B[k, i] = T[0, i] + l1 * (T[1, i] - T[0, i]) + l2 * (T[2, i] - T[0, i])
            f_B[k, i] = 0.0
        s = live[live.shape[0] - 1]
        if sm.rank[s, b] > 0:
            Mb = sm.Mr[s, b]
            for i in range(6):
                tn[i] = 0.0
                if soft:
                    tn[i] = kappa * (Mb[i, 3] * nrm[g, 0] + Mb[i, 4] * nrm[g, 1]
                                     + Mb[i, 5] * nrm[g, 2])
            _point_fit(Mb, sm.t[s, b], T, l1, l2, D, tn, soft, m, An, x, norms, res, w, pas,
                       blk, idx, Lm, y, z, act[S - 1], 0)
            step = 2 if soft else 1
            for e in range(m):
                be = x[e * step]
                if soft:
                    be += x[e * step + 1]
                for i in range(3):
                    f_B[k, i] += be * D[e, i]
