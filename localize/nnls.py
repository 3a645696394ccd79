"""Small dense non-negative least squares, compiled: the inner loop of every search.

``min ||A x − b||, x ≥ 0`` by Lawson–Hanson on unit-normalized columns. Problems are tiny
(rows = rank of the link's reduced map ≤ 6, columns = generators ≤ ~70), so the kernel never
forms the m × m Gram matrix (columns are stored as rows, contiguous): the gradient is
``Aᵀ(b − Ax)`` (r·m flops) and only the passive set (≤ r columns, they stay
independent) is factored, by modified Gram–Schmidt. Columns that are zero or dependent on
the passive set are skipped, which keeps rank-deficient problems (scipy's nnls returns
~1e15 coefficients there) well behaved. :func:`nnls_warm` starts from a guessed passive set
(the search's parent node's), to the same optimum.

Kernels work on caller-owned scratch so the search loops allocate nothing per problem.
"""

from __future__ import annotations

import numpy as np
from numba import njit

DEPENDENT = 1e-8  # a unit column this close to the span of the passive set is dependent


def _kernels(R: int):
    """The NNLS kernels for problems of R rows, R a compile-time constant (the search pads
    every body's problem to 6 rows with zeros: fixed loop bounds are unrolled, ~20 % less
    time per solve), or R = 0 for any row count (At.shape[1])."""

    @njit(cache=True)
    def _passive_solve(At, b, idx, k, Lm, y, z):
        """Least squares on the k passive (unit) columns ``At[idx[:k]]``: z (k,); False if one
        is within DEPENDENT of the span of the others.

        Modified Gram–Schmidt (Q in ``Lm[:k, :r]``, R[a, c] in ``Lm[a, r + c]``; Lm has ≥ k
        rows and ≥ r + k columns; z needs ≥ max(k, r) entries): the pivot is a distance, not its
        square as in a Cholesky of the Gram matrix, so nearly parallel columns (the corners of a
        flat cluster) are still solved accurately instead of being blocked, which stopped
        Lawson–Hanson short of the optimum (by up to 5e-4 of the residual, measured)."""
        r = At.shape[1] if R == 0 else R
        for i in range(k):
            gi = idx[i]
            for p in range(r):
                Lm[i, p] = At[gi, p]
            for j in range(k):
                Lm[i, r + j] = 0.0
            for j in range(i):
                s = 0.0
                for p in range(r):
                    s += Lm[j, p] * Lm[i, p]
                Lm[j, r + i] = s
                for p in range(r):
                    Lm[i, p] -= s * Lm[j, p]
            nrm = 0.0
            for p in range(r):
                nrm += Lm[i, p] * Lm[i, p]
            nrm = np.sqrt(nrm)
            if nrm <= DEPENDENT:
                return False
            Lm[i, r + i] = nrm
            inv = 1.0 / nrm
            for p in range(r):
                Lm[i, p] *= inv
        # y = Qᵀb by the same sequence of projections applied to b (MGS on [A b]: backward
        # stable least squares with a single orthogonalization pass); z is the scratch
        for p in range(r):
            z[p] = b[p]
        for i in range(k):
            s = 0.0
            for p in range(r):
                s += Lm[i, p] * z[p]
            y[i] = s
            for p in range(r):
                z[p] -= s * Lm[i, p]
        for i in range(k - 1, -1, -1):
            s = y[i]
            for j in range(i + 1, k):
                s -= Lm[i, r + j] * z[j]
            z[i] = s / Lm[i, r + i]
        return True


    @njit(cache=True)
    def nnls_inplace(At, m, b, x, norms, res, w, passive, blocked, idx, Lm, y, z):
        """NNLS on the first ``m`` columns, stored as rows of ``At`` (≥m, r) (contiguous columns:
        the kernel's inner loops run over r ≤ 6 adjacent numbers). At is overwritten by its
        unit-normalized copy.

        Scratch: norms, w (≥m,) float; passive, blocked (≥m,) bool; idx (≥m,) int;
        Lm (≥m, ≥m + r); y (≥m,), z (≥max(m, r)); res (r,). Writes x[:m] (coefficients of the
        *original* columns) and returns ``||A x − b||²`` with ``A = At[:m].T``.
        """
        return nnls_warm(At, m, b, x, norms, res, w, passive, blocked, idx, Lm, y, z, idx, 0)[0]


    @njit(cache=True)
    def nnls_warm(At, m, b, x, norms, res, w, passive, blocked, idx, Lm, y, z, init, n_init):
        """:func:`nnls_inplace` from a guessed passive set.

        ``init[:n_init]``: columns guessed to be positive at the optimum (a related problem's
        solution: the search's parent node). The guess is reduced to a feasible start (least
        squares on it, columns with non-positive coefficients dropped until the rest are
        positive) and Lawson–Hanson continues from there; the optimum is the same (the
        projection of b on the cone is unique), a good guess only saves iterations. Should the
        warm run stop short of the optimality conditions (nearly parallel columns can block a
        column that a cold run would keep), it is redone cold: the result is then exactly the
        cold one.

        Returns (``||A x − b||²``, k) with the k ≤ r final passive columns in ``init[:k]``
        (init holds ≥ r entries; it may be the scratch ``idx`` when n_init is 0).
        """
        r = At.shape[1] if R == 0 else R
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
        bnorm = np.sqrt(bnorm2)
        for j in range(m):
            if norms[j] > lim:
                inv = 1.0 / norms[j]
                for i in range(r):
                    At[j, i] *= inv
        tol = 1e-13 * max(bnorm, 1e-300)
        zero_tol = 1e-15 * max(bnorm, 1.0)
        res2 = _lawson_hanson(At, m, b, x, norms, lim, tol, zero_tol, res, passive, blocked, idx,
                              Lm, y, z, init, n_init, w)
        if n_init > 0:
            # optimality: no usable column may improve the fit (the run stopped because no
            # unblocked one can, so only the blocked ones need checking)
            for j in range(m):
                if passive[j] or not blocked[j] or norms[j] <= lim:
                    continue
                s = 0.0
                for i in range(r):
                    s += At[j, i] * res[i]
                if s > tol:
                    res2 = _lawson_hanson(At, m, b, x, norms, lim, tol, zero_tol, res, passive,
                                          blocked, idx, Lm, y, z, init, 0, w)
                    break
        kout = 0
        for j in range(m):
            if norms[j] > lim:
                x[j] = x[j] / norms[j]
            else:
                x[j] = 0.0
            if passive[j] and kout < init.shape[0]:
                init[kout] = j
                kout += 1
        return res2, kout


    @njit(cache=True)
    def _mgs_add(At, j, k, Lm, y, rb):
        """Append unit column ``At[j]`` to the passive set's modified Gram–Schmidt
        factorization of k columns (Q rows in ``Lm[:k, :r]``, R[a, c] in ``Lm[a, r + c]``) and
        project it out of rb (b minus its projection on the first k columns: y[k] = q·rb).
        False (nothing changed) when the column is within DEPENDENT of their span.

        Appending in the passive set's order gives, bit for bit, the factorization that
        :func:`_passive_solve` computes from scratch in that order; only the new column costs
        (O(k r) instead of O(k² r) per Lawson–Hanson step)."""
        r = At.shape[1] if R == 0 else R
        for p in range(r):
            Lm[k, p] = At[j, p]
        for i in range(k):
            s = 0.0
            for p in range(r):
                s += Lm[i, p] * Lm[k, p]
            Lm[i, r + k] = s
            for p in range(r):
                Lm[k, p] -= s * Lm[i, p]
        nrm = 0.0
        for p in range(r):
            nrm += Lm[k, p] * Lm[k, p]
        nrm = np.sqrt(nrm)
        if nrm <= DEPENDENT:
            return False
        Lm[k, r + k] = nrm
        inv = 1.0 / nrm
        for p in range(r):
            Lm[k, p] *= inv
        s = 0.0
        for p in range(r):
            s += Lm[k, p] * rb[p]
        y[k] = s
        for p in range(r):
            rb[p] -= s * Lm[k, p]
        return True

    @njit(cache=True)
    def _back_solve(Lm, y, k, r, z):
        # z[:k] = R⁻¹ y (R upper triangular in Lm[:k, r:r + k])
        for i in range(k - 1, -1, -1):
            s = y[i]
            for j in range(i + 1, k):
                s -= Lm[i, r + j] * z[j]
            z[i] = s / Lm[i, r + i]

    @njit(cache=True)
    def _refactor(At, b, idx, k, Lm, y, rb, passive, x):
        """Factor the passive columns ``idx[:k]`` afresh in their order; a column found
        dependent (rounding, after others left) leaves the passive set. Returns the count."""
        r = At.shape[1] if R == 0 else R
        for p in range(r):
            rb[p] = b[p]
        n = 0
        for i in range(k):
            j = idx[i]
            if _mgs_add(At, j, n, Lm, y, rb):
                idx[n] = j
                n += 1
            else:
                passive[j] = False
                x[j] = 0.0
        return n

    @njit(cache=True)
    def _lawson_hanson(At, m, b, x, norms, lim, tol, zero_tol, res, passive, blocked, idx, Lm, y,
                       z, init, n_init, w):
        """Lawson–Hanson on unit columns At[:m] (zero ones, ``norms`` ≤ lim, never used) from
        the passive guess ``init[:n_init]``; fills x, res = b − Ax, passive; returns ||res||².

        The passive set is kept as a list in order of entry (``idx[:k]``) with its
        Gram–Schmidt factorization updated as columns enter (:func:`_mgs_add`) and
        recomputed only when some leave."""
        r = At.shape[1] if R == 0 else R
        # b minus its projection on the passive columns: in the (otherwise unused) scratch w
        rb = w if w.shape[0] >= r else np.empty(r)
        for j in range(m):
            x[j] = 0.0
            passive[j] = False
            blocked[j] = norms[j] <= lim  # unusable columns stay blocked for good
        for i in range(r):
            res[i] = b[i]
            rb[i] = b[i]
        k = 0
        if n_init > 0:
            # the guess, factored in its order (a dependent or oversized guess: start cold)
            ok = True
            for i in range(n_init):
                j = init[i]
                if 0 <= j < m and not blocked[j] and not passive[j]:
                    if k >= r or not _mgs_add(At, j, k, Lm, y, rb):
                        ok = False
                        break
                    passive[j] = True
                    idx[k] = j
                    k += 1
            if not ok:
                for i in range(k):
                    passive[idx[i]] = False
                k = 0
            while k > 0:
                _back_solve(Lm, y, k, r, z)
                neg = False
                for i in range(k):
                    if z[i] <= zero_tol:
                        passive[idx[i]] = False
                        neg = True
                if not neg:
                    for i in range(k):
                        x[idx[i]] = z[i]
                    break
                n = 0
                for i in range(k):
                    if passive[idx[i]]:
                        idx[n] = idx[i]
                        n += 1
                k = _refactor(At, b, idx, n, Lm, y, rb, passive, x)
            if k == 0:
                for i in range(r):
                    rb[i] = b[i]
            for i in range(r):
                s = b[i]
                for p in range(k):
                    s -= At[idx[p], i] * x[idx[p]]
                res[i] = s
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
            moved = False
            if k < r and _mgs_add(At, jbest, k, Lm, y, rb):
                passive[jbest] = True
                idx[k] = jbest
                k += 1
                for _inner in range(m + 1):
                    _back_solve(Lm, y, k, r, z)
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
                    # step towards z until the first coefficient hits zero; only that one
                    # and coefficients at or below zero leave (a tolerance here would also
                    # evict the column just added when the step is short, and block it: a
                    # premature stop)
                    alpha = np.inf
                    jmin = -1
                    for i in range(k):
                        if z[i] <= 0.0:
                            d = x[idx[i]] - z[i]
                            if d > 0.0:
                                a = x[idx[i]] / d
                                if a < alpha:
                                    alpha = a
                                    jmin = idx[i]
                    if not np.isfinite(alpha):
                        alpha = 0.0
                    n = 0
                    for i in range(k):
                        j = idx[i]
                        x[j] += alpha * (z[i] - x[j])
                        if x[j] <= 0.0 or j == jmin:
                            x[j] = 0.0
                            passive[j] = False
                        else:
                            idx[n] = j
                            n += 1
                    moved = True
                    k = _refactor(At, b, idx, n, Lm, y, rb, passive, x)
                    if k == 0:
                        break
            for i in range(r):
                res[i] = b[i]
            for p in range(k):
                j = idx[p]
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
        return res2

    return _passive_solve, nnls_inplace, nnls_warm, _lawson_hanson


_passive_solve, nnls_inplace, nnls_warm, _lawson_hanson = _kernels(0)
# the search's kernels: problems padded to 6 rows (zero rows beyond a body's rank)
_passive_solve6, nnls_inplace6, nnls_warm6, _lawson_hanson6 = _kernels(6)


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
        self.Lm = np.zeros((m, m + r))
        self.y = np.zeros(m)
        self.z = np.zeros(max(m, r))


@njit(cache=True)
def nnls(A, b, x):
    """Solve ``min ||A x − b||, x ≥ 0`` for A (r, m), b (r,); writes x (m,), returns ||Ax−b||²."""
    r, m = A.shape
    At = np.ascontiguousarray(A.T)
    M = max(m, 1)
    return nnls_inplace(At, m, b, x, np.zeros(M), np.zeros(r), np.zeros(M),
                        np.zeros(M, dtype=np.bool_), np.zeros(M, dtype=np.bool_),
                        np.zeros(M, dtype=np.int64), np.zeros((M, M + r)), np.zeros(M),
                        np.zeros(max(M, r)))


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
    Lm = np.zeros((M, M + r))
    y = np.zeros(M)
    z = np.zeros(max(M, r))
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
