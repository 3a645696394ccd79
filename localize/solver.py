"""Single-contact hypothesis fits (paper §3) under the contact constraints, as NNLS.

For a body with whitened wrench-to-torque map ``Aw`` (n, 6) (``Aw = L^-1 A``), an SVD keeps
its rank-r row space: ``||Aw G β − τw||² = ||M G β − t||² + ||τ⊥||²`` with ``M = S_r V_rᵀ``
(r, 6), ``t = U_rᵀ τw``. Every face then is an r × m NNLS problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from touchloc.localize.nnls import solve_batch


@dataclass(frozen=True)
class Reduced:
    """One body's problem in its row space: M (r, 6), t (r,), perp2 = ||τ⊥||², rank r."""

    M: np.ndarray
    t: np.ndarray
    perp2: float
    rank: int


def reduce(Aw: np.ndarray, tw: np.ndarray, rtol: float = 1e-9) -> Reduced:
    """Row-space reduction of whitened map ``Aw`` (n, 6) and whitened torque ``tw`` (n,)."""
    U, S, Vt = np.linalg.svd(Aw, full_matrices=False)
    r = int(np.sum(S > rtol * S[0])) if S.size and S[0] > 0 else 0
    M = S[:r, None] * Vt[:r]
    t = U[:, :r].T @ tw
    perp2 = max(float(tw @ tw - t @ t), 0.0)
    return Reduced(M=M, t=t, perp2=perp2, rank=r)


def fit_features(red: Reduced, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fit every feature with generators ``G`` (F, m, 6): coefficients (F, m) ≥ 0 and
    whitened squared residuals (F,)."""
    if red.rank == 0:
        return np.zeros(G.shape[:2]), np.full(G.shape[0], red.perp2)
    C = np.einsum("rk,fmk->frm", red.M, G)
    beta, r2 = solve_batch(C, red.t)
    return beta, r2 + red.perp2


def wrenches(G: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """Fitted wrenches (K, 6) ``Σ_j β_j G_j`` of features G (K, m, 6), beta (K, m)."""
    return np.einsum("km,kmi->ki", beta, G)


def contact_points(
    T: np.ndarray, normals: np.ndarray, w: np.ndarray, corner_w: np.ndarray, determined: bool
) -> np.ndarray:
    """Contact points (K, 3) on triangles T (K, 3, 3) explaining wrenches ``w`` (K, 6).

    When the wrench is determined by the joints (rank 6) the point is where its line of action
    meets the face plane, exact for a point contact; otherwise the corner-weighted centre of
    pressure ``Σ_j c_j v_j / Σ c`` (``corner_w`` (K, 3)), the only information left.
    """
    s = corner_w.sum(axis=1, keepdims=True)
    cop = np.einsum("kj,kji->ki", corner_w / np.where(s > 0, s, 1.0), T)
    cop = np.where(s > 0, cop, T.mean(axis=1))
    if not determined:
        return cop
    f, m = w[:, :3], w[:, 3:]
    ff = np.einsum("ki,ki->k", f, f)
    p0 = np.cross(f, m) / np.where(ff > 0, ff, 1.0)[:, None]
    nf = np.einsum("ki,ki->k", normals, f)
    ok = (ff > 0) & (np.abs(nf) > 1e-12 * np.sqrt(np.maximum(ff, 1e-300)))
    sline = np.einsum("ki,ki->k", normals, T[:, 0] - p0) / np.where(ok, nf, 1.0)
    p = p0 + sline[:, None] * f
    return np.where(ok[:, None], p, cop)
