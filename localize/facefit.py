"""Compiled fits of given faces and points: brute force, selected faces, nodes, points.

Every kernel reads one :class:`~touchloc.localize.columns.Problem` (the query's reduced maps
and the searched faces). :func:`brute_force` fits every face (the reference of the searches),
:func:`solve_faces` a list of them, :func:`face_points` turns fitted coefficients into world
contact points and forces, :func:`node_bound` bounds one tree node, :func:`point_residuals`
fits single point contacts (the particle filter's measurement model).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from touchloc.localize.columns import face_cols, nnls_scratch, node_cols
from touchloc.localize.nnls import nnls_inplace6


@njit(cache=True)
def brute_force(P, r2):
    """Residuals r2 (F,) of every global face of :class:`Problem` ``P`` (whitened, squared,
    ||τ⊥||² included): the reference every search is tested against."""
    Mr, t, perp2, rank, face_body = P.Mr, P.t, P.perp2, P.rank, P.face_body
    tri, dirs, nrm, kappa = P.tri, P.dirs, P.nrm, P.kappa
    F = tri.shape[0]
    m = dirs.shape[1]
    ncol = 3 * m * (2 if kappa > 0 else 1)
    An, norms, res, w, pas, blk, idx, Lm, y, z = nnls_scratch(6, ncol)
    x = np.zeros(ncol)
    for g in range(F):
        b = face_body[g]
        r = rank[b]
        if r == 0:
            r2[g] = perp2[b]
            continue
        face_cols(Mr[b], 6, tri[g], dirs[g], nrm[g], kappa, An)
        r2[g] = nnls_inplace6(An, ncol, t[b], x, norms, res, w, pas, blk, idx, Lm, y,
                             z) + perp2[b]


@njit(cache=True)
def solve_faces(P, gs, r2, beta):
    """Residuals r2 (K,) and relaxed-fit coefficients beta (K, ncol) of global faces ``gs``
    (K,) of :class:`Problem` ``P``."""
    Mr, t, perp2, rank, face_body = P.Mr, P.t, P.perp2, P.rank, P.face_body
    tri, dirs, nrm, kappa = P.tri, P.dirs, P.nrm, P.kappa
    ncol = beta.shape[1]
    An, norms, res, w, pas, blk, idx, Lm, y, z = nnls_scratch(6, ncol)
    for k in range(gs.shape[0]):
        g = gs[k]
        b = face_body[g]
        r = rank[b]
        if r == 0:
            r2[k] = perp2[b]
            for j in range(ncol):
                beta[k, j] = 0.0
            continue
        face_cols(Mr[b], 6, tri[g], dirs[g], nrm[g], kappa, An)
        r2[k] = nnls_inplace6(An, ncol, t[b], beta[k], norms, res, w, pas, blk, idx, Lm, y,
                             z) + perp2[b]


@njit(cache=True)
def face_points(P, gs, beta, out_p, out_f, out_n):
    """World contact points (m), forces (N) and normals (K, 3) of global faces ``gs`` (K,) of
    :class:`Problem` ``P`` with NNLS coefficients ``beta`` (K, ncol), bodies posed by P.X: the
    fitted wrench's line
    of action met with the face plane where the body's map has rank 6, else the
    corner-weighted centre of pressure."""
    tri, nrm, dirs, kappa, face_body, rank, X = P.tri, P.nrm, P.dirs, P.kappa, P.face_body, \
        P.rank, P.X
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
def node_bound(P, b, corners, ndirs, ndir):
    """Lower bound (whitened squared residual) of one node of body ``b`` of :class:`Problem`
    ``P``: its box ``corners`` (8, 3) m, cone edges ``ndirs`` (D, 3) of which ``ndir`` used
    (:class:`hierarchy.Tree`). Cold solve, the reference of the search's warm ones."""
    Mr, t, perp2, rank, soft = P.Mr, P.t, P.perp2, P.rank, P.kappa > 0.0
    r = rank[b]
    if r == 0:
        return perp2[b]
    ncol = 8 * ndirs.shape[0] + 6
    An, norms, res, w, pas, blk, idx, Lm, y, z = nnls_scratch(6, ncol)
    x = np.zeros(ncol)
    nc = node_cols(Mr[b], 6, corners, ndirs, ndir, soft, An)
    return nnls_inplace6(An, nc, t[b], x, norms, res, w, pas, blk, idx, Lm, y, z) + perp2[b]


@njit(cache=True)
def point_residuals(Pb, body, p_B, n_B, dirs, r2, beta):
    """Residuals r2 (P,) of single-point contacts of :class:`Problem` ``Pb`` at body-frame
    points p_B (P, 3) m with outward normals n_B (P, 3) on bodies ``body`` (P,), cone edges
    dirs (P, m, 3); coefficients beta (P, m·s). The particle filter's measurement model."""
    Mr, t, perp2, rank, kappa = Pb.Mr, Pb.t, Pb.perp2, Pb.rank, Pb.kappa
    P = p_B.shape[0]
    m = dirs.shape[1]
    soft = kappa > 0.0
    ncol = m * (2 if soft else 1)
    An, norms, res, w, pas, blk, idx, Lm, y, z = nnls_scratch(6, ncol)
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
