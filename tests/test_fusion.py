"""Temporal fusion (Localizer.update): the fused search against brute force over the fused
objective, and its behaviour on persistent, sliding and changing contacts."""

from __future__ import annotations

import numpy as np
import pytest

from touchloc.bench.mesh import sample_contacts, truth_tau
from touchloc.localize import Localizer, RobotModel
from touchloc.meshes import urdf_path


@pytest.fixture(scope="module")
def curved():
    return RobotModel.from_urdf(urdf_path("curved"), surface="collision")


@pytest.fixture(scope="module")
def curved_locs(curved):
    return {s: Localizer(curved, strategy=s) for s in ("hierarchical", "brute-force")}


def moving(loc: Localizer, c: dict, rng, k: int = 8, amp: float = 0.08, sigma: float = 0.05,
           slide: np.ndarray | None = None):
    """(q, τ) samples of contact ``c`` held while the arm moves ``amp`` rad (largest joint)
    along a random direction, the force's magnitude varying ×[0.5, 1.5]; ``slide`` (3,) m:
    the point moves that far in the body frame over the window."""
    model = loc.model
    kb = int(loc.index.bodies[c["bi"]])
    d = rng.normal(size=model.n_joints)
    d /= np.abs(d).max()
    out = []
    for s in range(k):
        a = s / max(k - 1, 1)
        cs = dict(c, q=c["q"] + amp * a * d, f_B=c["f_B"] * (0.5 + a))
        if slide is not None:
            cs["p_B"] = c["p_B"] + a * slide
        tau = truth_tau(model, cs, kb)[0] + rng.normal(scale=sigma, size=model.n_joints)
        out.append((cs["q"], tau))
    return out


def per_sample(loc: Localizer, samples) -> np.ndarray:
    """Every face's relaxed residual in each sample, from single-shot fits: (S, F)."""
    faces = np.arange(len(loc.index.face_body))
    out = []
    for q, tau in samples:
        loc.prepare(q, tau)
        out.append(loc.solve_faces(faces)[0])
    return np.array(out)


def test_fused_search_equals_brute_force(curved_locs):
    H, B = curved_locs["hierarchical"], curved_locs["brute-force"]
    rng = np.random.default_rng(5)
    for c in sample_contacts(B, 6, rng):
        samples = moving(B, c, rng, k=6)
        # the fused objective after each sample: the single-shot residuals added up
        fused = np.cumsum(per_sample(B, samples), axis=0)
        H.reset()
        B.reset()
        inside = np.ones(fused.shape[1], dtype=bool)
        for j, (q, tau) in enumerate(samples):
            eh = H.update(q, tau, force=True)
            eb = B.update(q, tau, force=True)
            ref = fused[j]
            # the relaxed optimum is the brute-force minimum of the fused objective
            for e in (eh, eb):
                assert e.n_samples == j + 1
                assert abs(e.optimum.residual - ref.min()) <= 1e-9 * max(1.0, ref.min())
            assert (eh.best.body, eh.best.face) == (eb.best.body, eb.best.face) or \
                abs(eh.best.residual - eb.best.residual) <= 1e-9 * max(1.0, eb.best.residual)
            # the region intersects the fused regions (χ² of n·S dof) of the updates so far
            assert eh.region.threshold == eb.region.threshold
            inside &= ref <= eb.region.threshold
            assert eb.region.count == int(inside.sum())
            # the search knows less of the earlier regions (clusters it did not resolve): its
            # faces are all under the threshold, and no face of the intersection is left out
            assert eh.region.count <= (ref <= eb.region.threshold).sum()
            assert inside.sum() <= eh.region.count + eh.region.possible
        assert eh.region.threshold > H.region_threshold
        assert eh.stats["nnls_solves"] < eb.stats["nnls_solves"]


def test_fusion_pins_what_one_sample_cannot():
    """The planar arm's link 2 (two joints, in-plane forces, L = 1 m) leaves a family of exact
    fits in one τ. Each sample brings two equations and its own force (two unknowns), so only
    the friction cone, which moves with q, narrows the family: at 0.1 rad the point is within
    5 % of L in about half the trials, against about one in six from one τ."""
    model = RobotModel.from_urdf(urdf_path("planar"), in_plane=True)
    loc = Localizer(model, strategy="hierarchical")
    rng = np.random.default_rng(2)
    cs = [c for c in sample_contacts(loc, 80, rng) if loc._body_names[c["bi"]] == "link2"]
    single = fused = 0
    for c in cs[:20]:
        samples = moving(loc, c, rng, k=10, amp=0.1, sigma=0.01)
        p_W = truth_tau(model, dict(c, q=samples[-1][0]), int(loc.index.bodies[c["bi"]]))[1]
        e1 = loc.localize(*samples[-1], force=True)
        loc.reset()
        for q, tau in samples:
            e = loc.update(q, tau, force=True)
        single += np.linalg.norm(e1.best.point_world - p_W) < 0.05
        fused += np.linalg.norm(e.best.point_world - p_W) < 0.05
    assert fused >= 8 and fused >= 2 * single, (fused, single)


def test_samples_kept(curved_locs):
    loc = curved_locs["hierarchical"]
    rng = np.random.default_rng(1)
    c = sample_contacts(loc, 1, rng)[0]
    kb = int(loc.index.bodies[c["bi"]])
    tau = truth_tau(loc.model, c, kb)[0]
    loc.reset()
    # the arm still: a sample adds nothing on the point and is not kept
    for _ in range(3):
        assert loc.update(c["q"], tau, force=True).n_samples == 1
    # moving: one more per sample, up to the window, then the oldest leaves
    for i in range(loc.fusion_window + 3):
        q = c["q"] + 0.01 * (i + 1)
        e = loc.update(q, truth_tau(loc.model, dict(c, q=q), kb)[0], force=True)
        assert e.n_samples == min(i + 2, loc.fusion_window)
    loc.reset()
    assert loc.n_samples == 0
    # a sample the detector does not fire on is not fused
    assert not loc.update(c["q"], np.zeros(loc.model.n_joints)).detected
    assert loc.n_samples == 0


def test_region_shrinks_on_a_persistent_contact(curved_locs):
    loc = curved_locs["hierarchical"]
    rng = np.random.default_rng(7)
    for c in sample_contacts(loc, 6, rng):
        loc.reset()
        regions = [loc.update(q, tau, force=True).region
                   for q, tau in moving(loc, c, rng, k=8, sigma=0.05)]
        # certified and possible faces: the region as a set
        size = [r.count + r.possible for r in regions]
        assert all(b <= a for a, b in zip(size, size[1:])), size
        assert size[-1] < size[0]


def observed(loc: Localizer, cs: list[dict]) -> list[dict]:
    """The contacts on the curved arm's links 5–7 (moved by 5–7 joints: one τ resolves them;
    a contact on link 1 is explained as well by other links, one τ or many)."""
    return [c for c in cs if loc._body_names[c["bi"]] in ("link5", "link6", "link7")]


def test_sliding_contact_keeps_its_link(curved_locs):
    loc = curved_locs["hierarchical"]
    rng = np.random.default_rng(11)
    ok = n = 0
    for c in observed(loc, sample_contacts(loc, 30, rng))[:10]:
        # 1 cm along the face's plane over the window
        nrm = loc.index.nrm[c["g"]]
        t = np.cross(nrm, [1.0, 0, 0] if abs(nrm[0]) < 0.9 else [0, 1.0, 0])
        loc.reset()
        for q, tau in moving(loc, c, rng, k=10, slide=0.01 * t / np.linalg.norm(t)):
            e = loc.update(q, tau, force=True)
            assert e.stats["restarted"] == 0.0
        n += 1
        ok += e.best.link == loc._body_names[c["bi"]] and e.n_samples == 10
    assert n == 10 and ok >= 9


def test_a_new_contact_restarts_the_fusion(curved_locs):
    loc = curved_locs["hierarchical"]
    rng = np.random.default_rng(13)
    cs = observed(loc, sample_contacts(loc, 60, rng))
    pairs = [(a, b) for a, b in zip(cs[::2], cs[1::2]) if a["bi"] != b["bi"]][:6]
    restarted = 0
    for a, b in pairs:
        loc.reset()
        for q, tau in moving(loc, a, rng, k=6):
            e = loc.update(q, tau, force=True)
            assert e.stats["restarted"] == 0.0
        # contact b at a's last configuration: another link, another force
        b = dict(b, q=q)
        for q2, tau2 in moving(loc, b, rng, k=3):
            e = loc.update(q2, tau2, force=True)
            if e.stats["restarted"]:
                break
        restarted += e.stats["restarted"] == 1.0 and e.n_samples == 1
    assert len(pairs) == 6 and restarted == 6


def test_fusion_settings_are_checked(curved):
    for kw in ({"fusion_window": 0}, {"fusion_move": -1.0}, {"restart_rate": 1.0}):
        with pytest.raises(ValueError, match="fusion_window|restart_rate"):
            Localizer(curved, **kw)
