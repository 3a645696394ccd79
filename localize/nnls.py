"""Small dense non-negative least squares, compiled: the inner loop of every search.

``min ||A x − b||, x ≥ 0`` by Lawson–Hanson on the Gram matrix of the unit-normalized
columns. Problems are tiny (rows = joints seeing the link ≤ 7 after reduction, columns =
generators ≤ ~50), so a hand-rolled Cholesky beats LAPACK calls. Columns that are zero or
linearly dependent on the passive set are skipped, which keeps rank-deficient problems
(scipy's nnls returns ~1e15 coefficients there) well behaved.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _chol_solve(G, c, idx, k, z):
    """Solve G[idx,idx] z = c[idx] for the first k indices; False if (near) singular."""
    Lm = np.zeros((k, k))
    for i in range(k):
        gi = idx[i]
        for j in range(i + 1):
            gj = idx[j]
            s = G[gi, gj]
            for p in range(j):
                s -= Lm[i, p] * Lm[j, p]
            if i == j:
                if s <= 1e-11:
                    return False
                Lm[i, i] = np.sqrt(s)
            else:
                Lm[i, j] = s / Lm[j, j]
    y = np.empty(k)
    for i in range(k):
        s = c[idx[i]]
        for p in range(i):
            s -= Lm[i, p] * y[p]
        y[i] = s / Lm[i, i]
    for i in range(k - 1, -1, -1):
        s = y[i]
        for p in range(i + 1, k):
            s -= Lm[p, i] * z[p]
        z[i] = s / Lm[i, i]
    return True


@njit(cache=True)
def nnls(A, b, x):
    """Solve ``min ||A x − b||, x ≥ 0`` for A (r, m), b (r,); writes x (m,), returns ||Ax−b||²."""
    r, m = A.shape
    norms = np.zeros(m)
    for j in range(m):
        s = 0.0
        for i in range(r):
            s += A[i, j] * A[i, j]
        norms[j] = np.sqrt(s)
    nmax = norms.max() if m > 0 else 0.0
    usable = norms > 1e-12 * max(nmax, 1e-300)
    An = np.zeros((r, m))
    for j in range(m):
        if usable[j]:
            for i in range(r):
                An[i, j] = A[i, j] / norms[j]
    G = An.T @ An
    c = An.T @ b
    bnorm = np.sqrt(b @ b)
    tol = 1e-13 * max(bnorm, 1e-300)
    xs = np.zeros(m)
    passive = np.zeros(m, dtype=np.bool_)
    blocked = np.zeros(m, dtype=np.bool_)
    idx = np.empty(m, dtype=np.int64)
    z = np.empty(m)
    for _ in range(3 * m + 10):
        w = c - G @ xs
        jbest = -1
        wbest = tol
        for j in range(m):
            if usable[j] and not passive[j] and not blocked[j] and w[j] > wbest:
                wbest = w[j]
                jbest = j
        if jbest < 0:
            break
        passive[jbest] = True
        moved = False
        for _inner in range(m + 1):
            k = 0
            for j in range(m):
                if passive[j]:
                    idx[k] = j
                    k += 1
            if not _chol_solve(G, c, idx, k, z):
                # dependent on the passive set: cannot improve along it now
                passive[jbest] = False
                blocked[jbest] = True
                break
            allpos = True
            for i in range(k):
                if z[i] <= 0.0:
                    allpos = False
                    break
            if allpos:
                for j in range(m):
                    xs[j] = 0.0
                for i in range(k):
                    xs[idx[i]] = z[i]
                moved = True
                break
            alpha = np.inf
            for i in range(k):
                if z[i] <= 0.0:
                    d = xs[idx[i]] - z[i]
                    if d > 0.0:
                        a = xs[idx[i]] / d
                        if a < alpha:
                            alpha = a
            if not np.isfinite(alpha):
                alpha = 0.0
            for i in range(k):
                j = idx[i]
                xs[j] += alpha * (z[i] - xs[j])
                if xs[j] <= 1e-15 * max(bnorm, 1.0):
                    xs[j] = 0.0
                    passive[j] = False
            moved = True
        if moved:
            blocked[:] = False
            if jbest >= 0 and not passive[jbest]:
                blocked[jbest] = True
    res2 = 0.0
    for i in range(r):
        s = -b[i]
        for j in range(m):
            s += An[i, j] * xs[j]
        res2 += s * s
    for j in range(m):
        x[j] = xs[j] / norms[j] if usable[j] else 0.0
    return res2


@njit(cache=True)
def nnls_batch(C, b, X, r2):
    """NNLS for each problem ``C[f]`` (F, r, m) against one ``b`` (r,): fills X (F, m), r2 (F,)."""
    for f in range(C.shape[0]):
        r2[f] = nnls(C[f], b, X[f])


def solve(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """NNLS of one problem: coefficients (m,) and squared residual."""
    A = np.ascontiguousarray(A, dtype=float)
    x = np.zeros(A.shape[1])
    r2 = nnls(A, np.ascontiguousarray(b, dtype=float), x)
    return x, float(r2)


def solve_batch(C: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NNLS of problems C (F, r, m) against b (r,): coefficients (F, m), squared residuals (F,)."""
    C = np.ascontiguousarray(C, dtype=float)
    X = np.zeros((C.shape[0], C.shape[2]))
    r2 = np.zeros(C.shape[0])
    nnls_batch(C, np.ascontiguousarray(b, dtype=float), X, r2)
    return X, r2
