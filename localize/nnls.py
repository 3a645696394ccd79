"""Small dense non-negative least squares, compiled: the inner loop of every search.

``min ||A x − b||, x ≥ 0`` by Lawson–Hanson on unit-normalized columns. Problems are tiny
(rows = rank of the link's reduced map ≤ 6, columns = generators ≤ ~70), so the kernel never
forms the m × m Gram matrix (columns are stored as rows, contiguous): the gradient is
``Aᵀ(b − Ax)`` (r·m flops) and only the passive set (≤ r columns, they stay
independent) is factored, by a hand-rolled Cholesky. Columns that are zero or dependent on
the passive set are skipped, which keeps rank-deficient problems (scipy's nnls returns
~1e15 coefficients there) well behaved.

Kernels work on caller-owned scratch so the search loops allocate nothing per problem.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _passive_solve(At, b, idx, k, Lm, y, z):
    """Least squares on the k passive columns ``At[idx[:k]]``: z (k,); False if singular."""
    r = At.shape[1]
    for i in range(k):
        gi = idx[i]
        for j in range(i + 1):
            gj = idx[j]
            s = 0.0
            for p in range(r):
                s += At[gi, p] * At[gj, p]
            for p in range(j):
                s -= Lm[i, p] * Lm[j, p]
            if i == j:
                if s <= 1e-11:
                    return False
                Lm[i, i] = np.sqrt(s)
            else:
                Lm[i, j] = s / Lm[j, j]
    for i in range(k):
        s = 0.0
        gi = idx[i]
        for p in range(r):
            s += At[gi, p] * b[p]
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
def nnls_inplace(At, m, b, x, norms, res, w, passive, blocked, idx, Lm, y, z):
    """NNLS on the first ``m`` columns, stored as rows of ``At`` (≥m, r) (contiguous columns:
    the kernel's inner loops run over r ≤ 6 adjacent numbers). At is overwritten by its
    unit-normalized copy.

    Scratch: norms, w (≥m,) float; passive, blocked (≥m,) bool; idx (≥m,) int; Lm (≥m, ≥m);
    y, z (≥m,); res (r,). Writes x[:m] (coefficients of the *original* columns) and returns
    ``||A x − b||²`` with ``A = At[:m].T``.
    """
    r = At.shape[1]
    nmax = 0.0
    for j in range(m):
        s = 0.0
        for i in range(r):
            s += At[j, i] * At[j, i]
        s = np.sqrt(s)
        norms[j] = s
        if s > nmax:
            nmax = s
    lim = 1e-12 * max(nmax, 1e-300)
    bnorm2 = 0.0
    for i in range(r):
        bnorm2 += b[i] * b[i]
        res[i] = b[i]
    bnorm = np.sqrt(bnorm2)
    for j in range(m):
        x[j] = 0.0
        passive[j] = False
        blocked[j] = norms[j] <= lim  # unusable columns stay blocked for good
        if not blocked[j]:
            inv = 1.0 / norms[j]
            for i in range(r):
                At[j, i] *= inv
    tol = 1e-13 * max(bnorm, 1e-300)
    zero_tol = 1e-15 * max(bnorm, 1.0)
    k = 0
    for _ in range(3 * m + 10):
        jbest = -1
        wbest = tol
        for j in range(m):
            if passive[j] or blocked[j]:
                continue
            s = 0.0
            for i in range(r):
                s += At[j, i] * res[i]
            if s > wbest:
                wbest = s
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
            if not _passive_solve(At, b, idx, k, Lm, y, z):
                # dependent on the passive set: cannot improve along it now
                passive[jbest] = False
                blocked[jbest] = True
                k = 0
                for j in range(m):
                    if passive[j]:
                        idx[k] = j
                        k += 1
                break
            allpos = True
            for i in range(k):
                if z[i] <= 0.0:
                    allpos = False
                    break
            if allpos:
                for i in range(k):
                    x[idx[i]] = z[i]
                moved = True
                break
            alpha = np.inf
            for i in range(k):
                if z[i] <= 0.0:
                    d = x[idx[i]] - z[i]
                    if d > 0.0:
                        a = x[idx[i]] / d
                        if a < alpha:
                            alpha = a
            if not np.isfinite(alpha):
                alpha = 0.0
            for i in range(k):
                j = idx[i]
                x[j] += alpha * (z[i] - x[j])
                if x[j] <= zero_tol:
                    x[j] = 0.0
                    passive[j] = False
            moved = True
        for i in range(r):
            res[i] = b[i]
        for p in range(k):
            j = idx[p]
            if passive[j]:
                xj = x[j]
                for i in range(r):
                    res[i] -= At[j, i] * xj
        if moved:
            for j in range(m):
                if norms[j] > lim:
                    blocked[j] = False
            if not passive[jbest]:
                blocked[jbest] = True
    res2 = 0.0
    for i in range(r):
        res2 += res[i] * res[i]
    for j in range(m):
        if norms[j] > lim:
            x[j] = x[j] / norms[j]
        else:
            x[j] = 0.0
    return res2


class Scratch:
    """Work arrays for :func:`nnls_inplace` with up to ``m`` columns and ``r`` rows."""

    def __init__(self, r: int, m: int) -> None:
        self.At = np.zeros((m, r))
        self.norms = np.zeros(m)
        self.res = np.zeros(r)
        self.w = np.zeros(m)
        self.passive = np.zeros(m, dtype=np.bool_)
        self.blocked = np.zeros(m, dtype=np.bool_)
        self.idx = np.zeros(m, dtype=np.int64)
        self.Lm = np.zeros((m, m))
        self.y = np.zeros(m)
        self.z = np.zeros(m)


@njit(cache=True)
def nnls(A, b, x):
    """Solve ``min ||A x − b||, x ≥ 0`` for A (r, m), b (r,); writes x (m,), returns ||Ax−b||²."""
    r, m = A.shape
    At = np.ascontiguousarray(A.T)
    M = max(m, 1)
    return nnls_inplace(At, m, b, x, np.zeros(M), np.zeros(r), np.zeros(M),
                        np.zeros(M, dtype=np.bool_), np.zeros(M, dtype=np.bool_),
                        np.zeros(M, dtype=np.int64), np.zeros((M, M)), np.zeros(M),
                        np.zeros(M))


@njit(cache=True)
def nnls_batch(C, b, X, r2):
    """NNLS for each problem ``C[f]`` (F, r, m) against one ``b`` (r,): fills X (F, m), r2 (F,)."""
    F, r, m = C.shape
    M = max(m, 1)
    At = np.zeros((M, r))
    norms = np.zeros(M)
    res = np.zeros(r)
    w = np.zeros(M)
    passive = np.zeros(M, dtype=np.bool_)
    blocked = np.zeros(M, dtype=np.bool_)
    idx = np.zeros(M, dtype=np.int64)
    Lm = np.zeros((M, M))
    y = np.zeros(M)
    z = np.zeros(M)
    for f in range(F):
        for i in range(r):
            for j in range(m):
                At[j, i] = C[f, i, j]
        r2[f] = nnls_inplace(At, m, b, X[f], norms, res, w, passive, blocked, idx, Lm, y, z)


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
