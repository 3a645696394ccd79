"""Noise-free contacts on links whose joints determine them are recovered exactly."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from touchloc.bench.paper import planar_setup, run_trials
from touchloc.localize import Localizer
from touchloc.localize.contact import tangent_basis


@pytest.mark.parametrize("mode", ["paper", "constrained"])
def test_planar_features_recovered_exactly_without_noise(mode):
    model, feats, L = planar_setup()
    out = run_trials(3000, 0.0, seed=5, model=model, feats=feats, L=L)
    assert out[mode]["correct"].all()
    assert np.nanmax(out[mode]["err"]) < 1e-6


def _reachable(mesh: trimesh.Trimesh, p: np.ndarray, f: np.ndarray) -> bool:
    """Can an obstacle push at p along f without passing through the body first?"""
    d = -f / np.linalg.norm(f)
    hits = mesh.ray.intersects_any(ray_origins=[p + 1e-6 * d], ray_directions=[d])
    return not bool(hits[0])


@pytest.mark.parametrize("link", ["panda_link6", "panda_link7", "panda_hand"])
def test_panda_distal_links_exact(panda_visual, link):
    model = panda_visual
    loc = Localizer(model, friction=0.5, noise_std=0.05, strategy="brute-force")
    k = model.body_index(link)
    body = model.bodies[k]
    mesh = trimesh.Trimesh(body.triangles.reshape(-1, 3),
                           np.arange(3 * body.n_faces).reshape(-1, 3), process=False)
    rng = np.random.default_rng(7)
    on_link = np.flatnonzero(np.asarray(body.links)[body.face_link] == link)
    done = 0
    while done < 6:
        f = int(rng.choice(on_link))
        p_B = rng.dirichlet([2, 2, 2]) @ body.triangles[f]
        n = body.normals[f]
        t1, t2 = tangent_basis(n[None])
        a = rng.uniform(0, 2 * np.pi)
        f_B = 20.0 * (-n + 0.4 * (np.cos(a) * t1[0] + np.sin(a) * t2[0]))
        if not _reachable(mesh, p_B, f_B):
            continue
        q = rng.uniform(model.chain.lower, model.chain.upper)
        X_WB, A = model.body_poses(q)
        tau = A[k] @ np.concatenate([f_B, np.cross(p_B, f_B)])
        est = loc.localize(q, tau)
        p_W = X_WB[k, :3, :3] @ p_B + X_WB[k, :3, 3]
        assert est.detected
        assert est.best.link == link
        assert np.linalg.norm(est.best.point_world - p_W) < 1e-6
        np.testing.assert_allclose(est.best.force_world, X_WB[k, :3, :3] @ f_B, atol=1e-6)
        done += 1
