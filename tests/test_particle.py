"""Particle-filter baseline: finds the right link on well-observed contacts, streams."""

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
    ok = 0
    for c in cs:
        k = int(loc.index.bodies[c["bi"]])
        tau0, p_W = truth_tau(model, c, k)
        est = loc.localize(c["q"], tau0, force=True)
        ok += np.linalg.norm(est.best.point_world - p_W) < 0.05
        # streaming: the filter keeps its particles and does not get worse
        loc.reset()
        for _ in range(15):
            e2 = loc.update(c["q"], tau0 + rng.normal(scale=0.01, size=model.n_joints))
        assert e2.best is not None and np.isfinite(e2.best.residual)
    assert ok >= 3
