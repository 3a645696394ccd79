"""Single-point refinement of face fits, compiled.

A face's relaxed fit (forces at its three corners, what the searches certify) also holds
wrenches no single contact makes. :func:`refine_faces` fits one force in the face's cone at
one point of the triangle instead: Gauss–Newton on the point's barycentric coordinates with
the force eliminated (variable projection), from several starts. The relaxed residual bounds
the single-point fit from below.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from touchloc.localize.columns import nnls_scratch
from touchloc.localize.nnls import nnls_warm6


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
def refine_faces(P, gs, beta, iters, tol, lower, margin, r2, p_B, f_B, done):
    """Single point contacts on faces ``gs`` (K,) of :class:`~touchloc.localize.columns.Problem`
    ``P``: the best fit of one force f in the face's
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
    Mr, t, perp2, rank, face_body = P.Mr, P.t, P.perp2, P.rank, P.face_body
    tri, dirs, nrm, kappa = P.tri, P.dirs, P.nrm, P.kappa
    m = dirs.shape[1]
    soft = kappa > 0.0
    S = 2 if soft else 1
    nc = m * S
    An, norms, res, w, pas, blk, idx, Lm, y, z = nnls_scratch(6, nc)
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
