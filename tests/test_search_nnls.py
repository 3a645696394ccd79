"""The NNLS kernel and the warm-started node bounds of the branch and bound.

Lawson–Hanson's answer is certified by its optimality conditions: at x ≥ 0 with residual
u = b − Ax, no unit column may have aᵀu > 0 (else moving along it lowers the residual) and
the passive columns have aᵀu = 0. Both hold to rounding for cold and warm starts, including
the nearly parallel columns of flat clusters (box corners a hair apart), where a Cholesky of
the Gram matrix blocked columns and stopped short of the optimum.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.optimize import nnls as scipy_nnls

from touchloc.localize.bnb import guess_node, node_key
from touchloc.localize.columns import Problem, nnls_scratch
from touchloc.localize.contact import ContactModel, cone_directions
from touchloc.localize.facefit import brute_force, node_bound
from touchloc.localize.hierarchy import build_tree
from touchloc.localize.nnls import nnls_warm


def _problem(rng, r, m, flat):
    A = rng.normal(size=(r, m))
    if flat:
        # pairs of columns a hair apart, as the corners of a flat cluster's box
        h = m // 2
        A[:, h:2 * h] = A[:, :h] + 1e-9 * rng.normal(size=(r, h))
    return A, rng.normal(size=r) * 3


def _run(A, b, guess=()):
    r, m = A.shape
    At = np.ascontiguousarray(A.T.copy())
    M = max(m, 1)
    init = np.zeros(max(M, r), dtype=np.int64)
    init[:len(guess)] = guess
    x = np.zeros(M)
    r2, k = nnls_warm(At, m, b, x, np.zeros(M), np.zeros(r), np.zeros(M),
                      np.zeros(M, dtype=np.bool_), np.zeros(M, dtype=np.bool_),
                      np.zeros(M, dtype=np.int64), np.zeros((M, M + r)), np.zeros(M),
                      np.zeros(max(M, r)), init, len(guess))
    return r2, x, init[:k]


@pytest.mark.parametrize("flat", [False, True])
def test_nnls_optimality_cold_and_warm(flat):
    rng = np.random.default_rng(0)
    for _ in range(300):
        r = int(rng.integers(1, 7))
        m = int(rng.integers(2, 49))
        A, b = _problem(rng, r, m, flat)
        b2 = float(b @ b)
        r2, x, act = _run(A, b)
        assert (x >= 0).all()
        u = b - A @ x
        assert abs(float(u @ u) - r2) <= 1e-9 * b2
        An = A / np.linalg.norm(A, axis=0)
        # KKT: no column can lower the residual (nearly dependent ones to their distance)
        assert (An.T @ u).max() <= 1e-7 * np.sqrt(b2)
        xs, rs = scipy_nnls(An, b, maxiter=10_000)
        assert r2 <= rs ** 2 + 1e-9 * b2
        # warm starts from any guess (right, wrong, dependent) reach the same optimum
        for guess in (act, rng.choice(m, size=min(m, r), replace=False),
                      rng.choice(m, size=min(m, 3), replace=False)):
            w2, wx, _ = _run(A, b, guess)
            assert (wx >= 0).all()
            assert abs(w2 - r2) <= 1e-9 * b2


def _flat_and_round():
    box = trimesh.creation.box(extents=[0.1, 0.2, 0.3]).subdivide().subdivide()
    sph = trimesh.creation.icosphere(subdivisions=3, radius=0.06)
    sph.apply_translation([0.3, 0, 0])
    parts = [box, sph]
    T = np.concatenate([p.vertices[p.faces] for p in parts])
    N = np.concatenate([p.face_normals for p in parts])
    return T, N


@pytest.mark.parametrize("kind", ["friction", "soft"])
def test_warm_node_bound_below_every_leaf(kind):
    """A child's bound warm-started from its parent's solution is the cold bound, and it is
    below every face of the child (flat clusters included)."""
    T, N = _flat_and_round()
    cm = ContactModel(kind=kind, mu=0.5)
    tree = build_tree(T, N, cm, leaf_size=4)
    soft = kind == "soft"
    kappa = cm.torsion if soft else 0.0
    dirs = cone_directions(N, cm)
    fb = np.zeros(len(T), dtype=np.int64)
    parent = np.full(tree.n_nodes, -1)
    for nd in range(tree.n_nodes):
        for c in tree.child[nd]:
            if c >= 0:
                parent[c] = nd
    rng = np.random.default_rng(3)
    C = 8 * tree.dirs.shape[1] + 6
    scratch = nnls_scratch(6, C)
    xs = np.zeros(C)
    for _ in range(6):
        r = int(rng.integers(3, 7))
        Mr = np.zeros((1, 6, 6))
        Mr[0, :r] = rng.normal(size=(r, 6))
        t = np.zeros((1, 6))
        t[0, :r] = rng.normal(size=r) * 2
        perp2, rank = np.array([0.3]), np.array([r])
        r2 = np.zeros(len(T))
        P = Problem(Mr, t, perp2, rank, np.eye(4)[None], fb, T, N, dirs, np.ones(len(T)),
                    np.zeros(len(T), dtype=np.int64), float(kappa))
        brute_force(P, r2)
        for nd in rng.choice(np.flatnonzero(parent >= 0), size=60, replace=False):
            p = parent[nd]
            pact = np.zeros(6, dtype=np.int64)
            _, pk = node_key(Mr, t, perp2, rank, 0, tree.corners[p], tree.dirs[p],
                             tree.ndir[p], soft, 0.0, pact, 0, *scratch[:1], xs, *scratch[1:])
            act = np.zeros(6, dtype=np.int64)
            ng = guess_node(pact, pk, tree.corners[p], tree.dirs[p], tree.ndir[p],
                            tree.corners[nd], tree.dirs[nd], tree.ndir[nd], act)
            warm, _ = node_key(Mr, t, perp2, rank, 0, tree.corners[nd], tree.dirs[nd],
                               tree.ndir[nd], soft, 0.0, act, ng, *scratch[:1], xs,
                               *scratch[1:])
            cold = node_bound(P, 0, tree.corners[nd], tree.dirs[nd], tree.ndir[nd])
            tt = float(t[0] @ t[0])
            assert abs(warm - cold) <= 1e-8 * tt + 1e-12
            leaves = r2[tree.faces(nd)]
            assert warm <= leaves.min() * (1 + 1e-9) + 1e-12
            assert cold <= leaves.min() * (1 + 1e-9) + 1e-12


def test_six_row_kernel_matches_generic():
    """The search's kernel (problems padded to 6 rows with zeros) gives the generic
    kernel's answer."""
    from touchloc.localize.nnls import nnls_warm6

    rng = np.random.default_rng(5)
    for _ in range(200):
        r = int(rng.integers(1, 7))
        m = int(rng.integers(2, 49))
        A, b = _problem(rng, r, m, bool(rng.integers(2)))
        r2, x, _ = _run(A, b)
        At6 = np.zeros((m, 6))
        At6[:, :r] = A.T
        b6 = np.zeros(6)
        b6[:r] = b
        M = max(m, 6)
        x6 = np.zeros(M)
        v6, _ = nnls_warm6(At6, m, b6, x6, np.zeros(M), np.zeros(6), np.zeros(M),
                           np.zeros(M, dtype=np.bool_), np.zeros(M, dtype=np.bool_),
                           np.zeros(M, dtype=np.int64), np.zeros((M, M + 6)), np.zeros(M),
                           np.zeros(M), np.zeros(M, dtype=np.int64), 0)
        assert abs(v6 - r2) <= 1e-12 * max(float(b @ b), 1.0)
        np.testing.assert_allclose(x6[:m], x, rtol=1e-9, atol=1e-9 * np.abs(x).max())
