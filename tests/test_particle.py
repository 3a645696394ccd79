"""Particle-filter baseline: finds the right link on well-observed contacts, and streamed on a
persistent contact (``Localizer.update``) its estimate does not get worse."""

from __future__ import annotations

import numpy as np

from touchloc.bench.mesh import sample_contacts, truth_tau
from touchloc.localize import Localizer, RobotModel
from touchloc.meshes import urdf_path


def test_particle_filter_localizes_and_streams():
    model = RobotModel.from_urdf(urdf_path("curved"), surface="collision")
    loc = Localizer(model, strategy="particle", particle={"n_particles": 600, "seed": 1})
    rng = np.random.default_rng(4)
    cs = [c for c in sample_contacts(loc, 40, rng) if c["bi"] == len(loc.index.bodies) - 1][:5]
    ok = halved = kept = 0
    for c in cs:
        k = int(loc.index.bodies[c["bi"]])
        tau0, p_W = truth_tau(model, c, k)
        est = loc.localize(c["q"], tau0, force=True)
        ok += np.linalg.norm(est.best.point_world - p_W) < 0.05
        # streaming: the particles persist from sample to sample, so after 15 noisy samples
        # of the same contact the estimate is no worse than after the first (which starts
        # from particles spread uniformly over the surface)
        loc.reset()
        errs = []
        for _ in range(15):
            e2 = loc.update(c["q"], tau0 + rng.normal(scale=0.01, size=model.n_joints))
            assert e2.detected and e2.best is not None and np.isfinite(e2.best.residual)
            errs.append(float(np.linalg.norm(e2.best.point_world - p_W)))
        kept += errs[-1] <= errs[0] + 0.002  # 2 mm: the random walk's own jitter
        halved += errs[-1] < 0.5 * errs[0]
    assert ok >= 3
    # a random walk of 600 particles is not monotone: one contact of the five may wander
    # (index version 4, seed 4: 190 -> 218 mm on one, the others converge to 0.3-52 mm)
    assert kept >= 4
    assert halved >= 3  # and it mostly converges (a filter without memory would not)


def test_first_fused_sample_is_the_single_shot_answer():
    """Other strategies fuse the samples of a contact: the first one after ``reset`` is
    ``localize``'s answer, bit for bit."""
    model = RobotModel.from_urdf(urdf_path("curved"), surface="collision")
    loc = Localizer(model)
    rng = np.random.default_rng(6)
    for c in sample_contacts(loc, 3, rng):
        k = int(loc.index.bodies[c["bi"]])
        tau = truth_tau(model, c, k)[0] + rng.normal(scale=0.05, size=model.n_joints)
        loc.reset()
        a, b = loc.update(c["q"], tau), loc.localize(c["q"], tau)
        assert a.detected == b.detected
        assert a.localized == b.localized
        if b.localized:
            assert a.n_samples == b.n_samples == 1
            assert (a.best.link, a.best.face) == (b.best.link, b.best.face)
            assert a.best.residual == b.best.residual
            assert a.region.count == b.region.count
            np.testing.assert_array_equal(a.best.point_world, b.best.point_world)
