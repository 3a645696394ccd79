"""Localizer strategies against brute force (the reference) and the true contact."""

from __future__ import annotations

import numpy as np
import pytest

from touchloc.bench.mesh import sample_contacts, truth_tau
from touchloc.localize import Localizer, NotDetected, RobotModel, kinematics
from touchloc.meshes import urdf_path


@pytest.fixture(scope="module")
def model():
    return RobotModel.from_urdf(urdf_path("curved"), surface="collision")


@pytest.fixture(scope="module")
def locs(model):
    return {s: Localizer(model, strategy=s, select="residual")
            for s in ("hierarchical", "brute-force")}


@pytest.fixture(scope="module")
def evidence_locs(model):
    return {s: Localizer(model, strategy=s, select="evidence")
            for s in ("hierarchical", "brute-force")}


def test_fast_kinematics_match(model):
    rng = np.random.default_rng(0)
    loc = Localizer(model, strategy="brute-force")
    for _ in range(5):
        q = rng.uniform(-2, 2, model.n_joints)
        X, A = model.body_poses(q)
        loc.prepare(q, np.zeros(model.n_joints))
        k = loc.index.bodies
        np.testing.assert_allclose(loc._X, X[k], atol=1e-12)
        np.testing.assert_allclose(loc._A, A[k], atol=1e-12)
        Xl = kinematics.forward_kinematics(model.chain, q)
        np.testing.assert_allclose(loc._X[0], Xl[model.bodies[k[0]].root], atol=1e-12)


def test_hierarchical_equals_brute_force(model, locs):
    H, B = locs["hierarchical"], locs["brute-force"]
    rng = np.random.default_rng(3)
    cs = sample_contacts(B, 25, rng)
    for c in cs:
        k = int(B.index.bodies[c["bi"]])
        tau = truth_tau(model, c, k)[0] + rng.normal(scale=0.05, size=model.n_joints)
        eh = H.localize(c["q"], tau, force=True)
        eb = B.localize(c["q"], tau, force=True)
        assert abs(eh.best.residual - eb.best.residual) <= 1e-9 * max(1.0, eb.best.residual)
        assert eh.stats["nnls_solves"] < eb.stats["nnls_solves"]
        # ranked hypotheses: the same residuals in the same order
        rh = [h.residual for h in eh.hypotheses]
        rb = [h.residual for h in eb.hypotheses]
        np.testing.assert_allclose(rh, rb, rtol=1e-9, atol=1e-12)
        # region: brute force's count lies between the certified and the possible faces
        if not eb.region.truncated:
            assert eh.region.count <= eb.region.count <= eh.region.count + eh.region.possible
        # region=False: the exact phase alone, same optimum
        ef = H.localize(c["q"], tau, force=True, region=False)
        assert ef.best.residual == eh.best.residual and len(ef.region.points) == 0


def test_evidence_bounds_and_selection(model, evidence_locs):
    H, B = evidence_locs["hierarchical"], evidence_locs["brute-force"]
    rng = np.random.default_rng(8)
    same = 0
    cs = sample_contacts(B, 25, rng)
    for c in cs:
        k = int(B.index.bodies[c["bi"]])
        tau = truth_tau(model, c, k)[0] + rng.normal(scale=0.05, size=model.n_joints)
        eh = H.localize(c["q"], tau, force=True)
        eb = B.localize(c["q"], tau, force=True)
        # the optimum is still exact, whatever link the evidence picks
        assert abs(eh.optimum.residual - eb.optimum.residual) <= 1e-9 * max(1.0,
                                                                           eb.optimum.residual)
        assert eh.best.residual >= eh.optimum.residual - 1e-12
        # brute force's exact mass per link lies inside the hierarchical search's bounds
        sh, sb = eh.stats["evidence_scale"], eb.stats["evidence_scale"]
        for lk, (lo, _hi) in eb.evidence.items():
            hlo, hhi = eh.evidence.get(lk, (0.0, 0.0))
            assert hlo * sh <= lo * sb * (1 + 1e-6) + 1e-300
            assert lo * sb <= hhi * sh * (1 + 1e-6) + 1e-300
        # the chosen face is the best on its body (up to the refinement's tie band, inside
        # which the face first along the force wins)
        on = [h.residual for h in eb.hypotheses if h.body == eb.best.body]
        assert eb.best.residual <= min(on) + 2 * B.refine_tol + 1e-9
        same += eh.best.body == eb.best.body
    # the hierarchical search weighs the links by bounds (faces it did not fit count at their
    # bound), so near-equal links may go the other way: a quality figure, not a guarantee
    # (index version 4: 14 / 16 / 19 of 25 at seeds 8 / 9 / 10; version 3's masks, which
    # kept the curved arm's buried faces, 18 / 18 / 20)
    assert same > len(cs) // 2


def test_region_covers_truth_and_locates(model, locs):
    H = locs["hierarchical"]
    rng = np.random.default_rng(5)
    cs = sample_contacts(H, 30, rng)
    cover, errs = 0, []
    for c in cs:
        k = int(H.index.bodies[c["bi"]])
        tau0, p_W = truth_tau(model, c, k)
        est = H.localize(c["q"], tau0 + rng.normal(scale=0.01, size=model.n_joints), force=True)
        body = model.bodies[k].name
        cover += est.region.contains_face(body, int(H.index.face_id[c["g"]]))
        if H._rank[c["bi"]] >= 6:
            errs.append(np.linalg.norm(est.best.point_world - p_W))
    assert cover >= 27
    assert np.median(errs) < 0.02


def test_noise_free_exact(model, locs):
    H = locs["hierarchical"]
    rng = np.random.default_rng(9)
    for c in sample_contacts(H, 10, rng):
        k = int(H.index.bodies[c["bi"]])
        est = H.localize(c["q"], truth_tau(model, c, k)[0], force=True)
        assert est.best.residual < 1e-6


def test_bad_input(model, locs):
    H = locs["hierarchical"]
    n = model.n_joints
    with pytest.raises(ValueError, match="length"):
        H.localize(np.zeros(n), np.zeros(n + 1))
    with pytest.raises(ValueError, match="non-finite"):
        H.localize(np.zeros(n), np.full(n, np.nan))
    with pytest.raises(ValueError, match="strategy"):
        Localizer(model, strategy="nope")
    est = H.localize(np.zeros(n), np.zeros(n))
    assert not est.detected and not est.localized
    with pytest.raises(NotDetected, match="nothing detected"):
        _ = est.best.link


def test_budget_status_falls_back(model, locs):
    """A heap too small for the search exhausts its budget: the localizer answers with the
    brute-force reference instead of a truncated search (and says so in ``stats``)."""
    small = Localizer(model, heap_budget=8, select="residual")
    H, B = locs["hierarchical"], locs["brute-force"]
    rng = np.random.default_rng(2)
    for c in sample_contacts(small, 3, rng):
        tau = truth_tau(model, c, int(small.index.bodies[c["bi"]]))[0]
        tau = tau + rng.normal(scale=0.05, size=model.n_joints)
        est = small.localize(c["q"], tau, force=True)
        ref = B.localize(c["q"], tau, force=True)
        assert est.stats.get("fallback") == 1.0
        assert est.stats["nnls_solves"] == ref.stats["nnls_solves"]  # every face was solved
        # the same ranking (which of a family's exact ties comes first is the index's order)
        assert est.best.link == ref.best.link
        np.testing.assert_allclose([h.residual for h in est.hypotheses],
                                   [h.residual for h in ref.hypotheses], rtol=1e-12, atol=0)
        # the default budget is ample: no fallback, fewer solves, the same optimum
        full = H.localize(c["q"], tau, force=True)
        assert "fallback" not in full.stats and full.stats["nnls_solves"] < ref.stats["nnls_solves"]
        assert abs(full.best.residual - ref.best.residual) <= 1e-9 * max(1.0, ref.best.residual)


def test_region_contains_its_unlisted_part(model):
    # a tight listing cap and region budget leave most of the region as clusters and
    # unlisted faces; contains() still answers for them, as contains_face() does
    loc = Localizer(model, max_region=5, region_budget=10)
    rng = np.random.default_rng(12)
    n_face = n_point = 0
    for c in sample_contacts(loc, 20, rng):
        k = int(loc.index.bodies[c["bi"]])
        tau0, p_W = truth_tau(model, c, k)
        est = loc.localize(c["q"], tau0 + rng.normal(scale=0.05, size=model.n_joints),
                           force=True)
        link = str(loc._link_names[c["g"]])
        if est.region.contains_face(model.bodies[k].name, int(loc.index.face_id[c["g"]])):
            n_face += 1
            n_point += est.region.contains(link, p_W, tol=1e-3)
        assert not est.region.contains(link, p_W + np.array([5.0, 0.0, 0.0]), tol=0.02)
    assert n_face >= 17 and n_point == n_face
