"""Single-point refinement of face fits (refine.refine_faces, Localizer.refine_faces).

Ground truth independent of the refinement: the point-contact residual of a given point
(facefit.point_residuals, the particle filter's measurement model) and the contact that
generated τ.
"""

from __future__ import annotations

import numpy as np
import pytest

from touchloc.bench.mesh import sample_contacts, truth_tau
from touchloc.localize import Localizer, RobotModel
from touchloc.localize.facefit import brute_force, point_residuals
from touchloc.meshes import urdf_path


@pytest.fixture(scope="module")
def loc():
    model = RobotModel.from_urdf(urdf_path("curved"), surface="collision")
    return Localizer(model, strategy="brute-force", select="residual")


def _point_r2(loc, g, p_B):
    """Point-contact residual at body-frame points p_B (P, 3) of face g."""
    ix = loc.index
    P = np.ascontiguousarray(np.atleast_2d(p_B), dtype=float)
    n = len(P)
    r2 = np.zeros(n)
    beta = np.zeros((n, ix.dirs.shape[1]))
    point_residuals(loc._problem, np.full(n, ix.face_body[g], dtype=np.int64), P,
                    np.repeat(ix.nrm[g][None], n, 0),
                    np.ascontiguousarray(np.repeat(ix.dirs[g][None], n, 0)), r2, beta)
    return r2


def _noisy_best_faces(loc, c, rng, k):
    """Prepare ``loc`` on contact ``c``'s τ plus noise (σ 0.05 N·m); the k best faces of the
    relaxed fit, by brute force."""
    ix = loc.index
    b = int(ix.bodies[c["bi"]])
    tau = truth_tau(loc.model, c, b)[0] + rng.normal(scale=0.05, size=loc.model.n_joints)
    loc.prepare(c["q"], tau)
    r2 = np.empty(len(ix.face_body))
    brute_force(loc._problem, r2)
    return np.argsort(r2, kind="stable")[:k]


def test_refine_recovers_noise_free_point_contacts(loc):
    """τ of one contact: the refined fit of its face is exact, at the contact point, with
    the contact's force (bodies moved by 6 joints: the point is unique)."""
    rng = np.random.default_rng(11)
    ix = loc.index
    checked = 0
    for c in sample_contacts(loc, 40, rng):
        k = int(ix.bodies[c["bi"]])
        tau, p_W = truth_tau(loc.model, c, k)
        stat = loc.prepare(c["q"], tau)
        if loc._rank[c["bi"]] < 6:
            continue
        g = np.array([c["g"]])
        r2, beta = loc.solve_faces(g)
        rr, pw, fw, done = loc.refine_faces(g, r2, beta)
        assert done[0]
        assert rr[0] <= 1e-9 * stat
        np.testing.assert_allclose(pw[0], p_W, atol=1e-6)
        R = loc._X[c["bi"], :3, :3]
        np.testing.assert_allclose(fw[0], R @ c["f_B"], atol=1e-5 * np.linalg.norm(c["f_B"]))
        checked += 1
    assert checked >= 10


def test_refine_between_relaxed_fit_and_point_fits(loc):
    """With noise, on the best faces: relaxed residual <= refined residual, the refined
    residual is the point-contact residual of the point it reports, and no worse than the
    point-contact fits at the face's centroid and vertices."""
    rng = np.random.default_rng(12)
    ix = loc.index
    for c in sample_contacts(loc, 15, rng):
        top = _noisy_best_faces(loc, c, rng, 8)
        rel, beta = loc.solve_faces(top)
        # every face refined: bounds of -inf
        rr, pw, _, done = loc.refine_faces(top, np.full(len(top), -np.inf), beta)
        assert done.all()
        for i, g in enumerate(top):
            assert rr[i] >= rel[i] * (1 - 1e-9) - 1e-12
            X = loc._X[ix.face_body[g]]
            p_B = X[:3, :3].T @ (pw[i] - X[:3, 3])
            at = _point_r2(loc, g, p_B)[0]
            assert abs(at - rr[i]) <= 1e-6 * max(1.0, rr[i])
            T = ix.tri[g]
            starts = np.vstack([T, T.mean(axis=0)])
            assert rr[i] <= _point_r2(loc, g, starts).min() * (1 + 1e-9) + 1e-9


def test_refine_skips_by_bound_independent_of_tie_order(loc):
    """Faces are skipped only when their bound exceeds the best fit before them by more than
    the tie band, faces of equal bounds together: the refined set does not depend on the
    order of equal bounds."""
    rng = np.random.default_rng(13)
    c = sample_contacts(loc, 1, rng)[0]
    top = _noisy_best_faces(loc, c, rng, 12)
    _, beta = loc.solve_faces(top)
    lower = np.zeros(len(top))  # one group of equal bounds: every face refined
    rr, _, _, done = loc.refine_faces(top, lower, beta)
    assert done.all()
    perm = rng.permutation(len(top))
    rr2, _, _, done2 = loc.refine_faces(top[perm], lower, beta[perm])
    assert done2.all()
    np.testing.assert_allclose(np.sort(rr2), np.sort(rr), rtol=0, atol=0)
    # bounds far above the first face's fit: the rest are skipped
    lower = np.concatenate([[0.0], np.full(len(top) - 1, rr.min() + 1e6)])
    rr3, _, _, done3 = loc.refine_faces(top, lower, beta)
    assert done3[0] and not done3[1:].any()
    np.testing.assert_array_equal(rr3[1:], lower[1:])


def test_answer_is_best_refined_of_the_top(loc):
    """est.best is the minimum single-point fit among the refined top faces (up to the tie
    band), est.optimum the relaxed optimum, below it."""
    rng = np.random.default_rng(14)
    ix = loc.index
    for c in sample_contacts(loc, 10, rng):
        k = int(ix.bodies[c["bi"]])
        tau = truth_tau(loc.model, c, k)[0] + rng.normal(scale=0.05, size=loc.model.n_joints)
        est = loc.localize(c["q"], tau, force=True)
        assert est.optimum.residual <= est.best.residual + 1e-12
        ref = [h.residual for h in est.hypotheses[: int(est.stats.get("refined", 0))]]
        if ref:
            assert est.best.residual <= min(ref) + 2 * loc.refine_tol + 1e-12
        # the reported point is on the face (inside its triangle, in the world)
        g = int(np.flatnonzero((ix.face_id == est.best.face)
                               & (ix.face_body == loc._body_names.index(est.best.body)))[0])
        X = loc._X[ix.face_body[g]]
        p_B = X[:3, :3].T @ (est.best.point_world - X[:3, 3])
        T = ix.tri[g]
        A = np.column_stack([T[1] - T[0], T[2] - T[0]])
        lam, *_ = np.linalg.lstsq(A, p_B - T[0], rcond=None)
        assert np.linalg.norm(A @ lam + T[0] - p_B) <= 1e-9
        assert lam.min() >= -1e-9 and lam.sum() <= 1 + 1e-9


def test_panda_refined_answers_agree_with_brute_force(panda_visual):
    """On Panda's visual meshes (large faces, exact ties, families on links moved by few
    joints): the hierarchical search's refined answer is brute force's, and the answer's
    point fit is never below the relaxed optimum."""
    H = Localizer(panda_visual, friction=0.5, noise_std=0.05)
    B = Localizer(panda_visual, friction=0.5, noise_std=0.05, strategy="brute-force")
    rng = np.random.default_rng(21)
    for c in sample_contacts(H, 24, rng):
        k = int(H.index.bodies[c["bi"]])
        tau = truth_tau(panda_visual, c, k)[0] + rng.normal(scale=0.05, size=7)
        eh = H.localize(c["q"], tau, force=True)
        eb = B.localize(c["q"], tau, force=True)
        assert abs(eh.best.residual - eb.best.residual) <= 1e-9 * max(1.0, eb.best.residual)
        # the same face where the answer is identifiable (bodies of lower rank fit families
        # of faces exactly: compare residuals there, docs/DESIGN.md §3.13)
        if H._rank[H._body_names.index(eh.best.body)] >= 5:
            assert (eh.best.body, eh.best.face) == (eb.best.body, eb.best.face)
        assert eh.best.residual >= eh.optimum.residual - 1e-12
        assert eh.stats["refined"] == eb.stats["refined"]
