"""Contact models: the linearized cone contains the Coulomb cone; generators span the physics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls as scipy_nnls

from touchloc.localize.contact import ContactModel, cone_directions, point_generators
from touchloc.localize.nnls import solve


def _random_normals(rng, k):
    n = rng.normal(size=(k, 3))
    return n / np.linalg.norm(n, axis=1, keepdims=True)


@pytest.mark.parametrize("edges", [3, 4, 8])
def test_circumscribed_cone_contains_every_coulomb_force(edges):
    rng = np.random.default_rng(0)
    model = ContactModel("friction", mu=0.5, edges=edges)
    n = _random_normals(rng, 50)
    D = cone_directions(n, model)
    for k in range(50):
        t = np.cross(n[k], rng.normal(size=3))
        t /= np.linalg.norm(t)
        f = -n[k] + 0.5 * t  # on the rim of the physical cone
        c, r2 = solve(D[k].T, f)
        assert r2 < 1e-18, "a force on the cone's rim must be a non-negative edge combination"
        # and the cone is not too loose: the edges themselves exceed the rim only by 1/cos(pi/m)
        tang = D[k] + n[k]
        np.testing.assert_allclose(np.linalg.norm(tang, axis=1), 0.5 / np.cos(np.pi / edges))


def test_frictionless_generators_reproduce_point_contact_wrench():
    rng = np.random.default_rng(1)
    T = rng.normal(size=(20, 3, 3))
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    G = point_generators(T, n, ContactModel("frictionless"))
    assert G.shape == (20, 3, 6)
    for k in range(20):
        bary = rng.dirichlet([1, 1, 1])
        p = bary @ T[k]
        f = -3.0 * n[k]
        w = np.concatenate([f, np.cross(p, f)])
        beta, _ = scipy_nnls(G[k].T, w)
        np.testing.assert_allclose(G[k].T @ beta, w, atol=1e-10)
        np.testing.assert_allclose(beta, 3.0 * bary, atol=1e-9)  # C1 + C2 are exactly beta >= 0


def test_point_outside_face_is_not_admissible():
    T = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    n = np.array([[0.0, 0, 1]])
    G = point_generators(T, n, ContactModel("friction", mu=0.3, edges=6))[0]
    p = np.array([1.0, 1.0, 0.0])  # outside the triangle
    f = np.array([0.0, 0.0, -1.0])
    _, r2 = solve(G.T, np.concatenate([f, np.cross(p, f)]))
    assert r2 > 1e-3


def test_soft_finger_spans_torsion_and_table2_counts():
    # a small face: friction at different corners can itself make a couple about the normal
    # (the vertex cone is a patch-contact relaxation), of size about mu * f_n * face size
    T = np.array([[[0.0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]]])
    n = np.array([[0.0, 0, 1]])
    soft = point_generators(T, n, ContactModel("soft", mu=0.5, edges=4, torsion=0.02))[0]
    p = np.array([0.002, 0.002, 0.0])
    f = np.array([0.1, 0.0, -1.0])
    w = np.concatenate([f, np.cross(p, f) + np.array([0, 0, 0.015])])  # torsion < 0.02 * 1 N
    _, r2 = solve(soft.T, w)
    assert r2 < 1e-18
    w_bad = np.concatenate([f, np.cross(p, f) + np.array([0, 0, 0.05])])
    assert solve(soft.T, w_bad)[1] > 1e-6
    # Table 2 (3-D): a frictionless face spans 3 wrench dimensions, a soft finger all 6
    ranks = [
        np.linalg.matrix_rank(point_generators(T, n, ContactModel(k, mu=0.5, edges=4))[0])
        for k in ("frictionless", "soft")
    ]
    assert ranks == [3, 6]


def test_bad_contact_parameters():
    with pytest.raises(ValueError, match="contact model"):
        ContactModel("sticky")
    with pytest.raises(ValueError, match="friction coefficient"):
        ContactModel("friction", mu=float("nan"))
    with pytest.raises(ValueError, match="edges"):
        ContactModel("friction", edges=2)


def test_nnls_matches_scipy_and_survives_rank_deficiency():
    rng = np.random.default_rng(2)
    for _ in range(500):
        r, m = rng.integers(2, 8), rng.integers(1, 30)
        A = rng.normal(size=(r, m)) * rng.uniform(1e-3, 1.0, size=m)
        b = rng.normal(size=r)
        x, r2 = solve(A, b)
        xs, rs = scipy_nnls(A, b, maxiter=2000)
        assert np.all(x >= 0)
        assert r2 <= rs**2 * (1 + 1e-8) + 1e-14
    # rank deficient: duplicated columns and a zero column; coefficients stay bounded
    A = rng.normal(size=(6, 4))
    A = np.concatenate([A, A, np.zeros((6, 1))], axis=1)
    b = A[:, :4] @ np.array([1.0, 2.0, 0.5, 0.0])
    x, r2 = solve(A, b)
    assert r2 < 1e-18 and np.abs(x).max() < 10
