"""Known free space: the point-in-arm test against trimesh, the pruning of exact ties, and the
premise on the simulator (a true contact's obstacle side is never where the arm has been)."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import trimesh

from touchloc.localize.freespace import DEPTHS, free_poses, inside_arm, link_poses, plausible
from touchloc.localize.kinematics import forward_kinematics

PLANAR = "touchloc/PlanarArmRecovery-v0"


@dataclass
class Hyp:
    point_world: np.ndarray
    normal_world: np.ndarray
    residual: float


def _env():
    env = gym.make(PLANAR)
    return env, env.unwrapped


def test_inside_arm_matches_trimesh_contains():
    env, u = _env()
    try:
        rng = np.random.default_rng(0)
        chain, G = u.model.chain, u.geometry
        q = u.scenario.q_start if u.scenario is not None else np.zeros(u.arm.dof)
        X = forward_kinematics(chain, q)
        # independent truth: trimesh's ray-cast containment in each posed hull
        hulls = []
        for name in G.links:
            T = X[u._frame_of[name]]
            for piece in G.meshes[name].split(only_watertight=False) or [G.meshes[name]]:
                h = piece.convex_hull.copy()
                h.apply_transform(T)
                hulls.append(h)
        lo = np.min([h.bounds[0] for h in hulls], axis=0) - 0.05
        hi = np.max([h.bounds[1] for h in hulls], axis=0) + 0.05
        P = lo + rng.random((4000, 3)) * (hi - lo)
        truth = np.zeros(len(P), bool)
        for h in hulls:
            truth |= trimesh.Trimesh(h.vertices, h.faces).contains(P)
        X_q = link_poses(chain, u._frame_of, q)
        got = inside_arm(G.halfspaces, X_q[None], P, tol=0.0)
        # ray casting is fragile exactly on faces: allow a few points within 1 mm of one
        near = np.min([np.abs(trimesh.proximity.signed_distance(h, P)) for h in hulls], axis=0)
        wrong = (got != truth) & (near > 1e-3)
        assert truth.sum() > 100 and not wrong.any()
        # several configurations: a point inside the arm in any one of them counts
        other = link_poses(chain, u._frame_of, q + 1.0)
        both = inside_arm(G.halfspaces, np.stack([other, X_q]), P, tol=0.0)
        assert (both >= got).all() and not inside_arm(G.halfspaces, other[None],
                                                      np.array([[100.0, 0, 0]]))[0]
    finally:
        env.close()


def test_plausible_drops_ties_inside_the_free_arm_and_keeps_the_best_otherwise():
    env, u = _env()
    try:
        chain, G = u.model.chain, u.geometry
        q = np.zeros(u.arm.dof)
        X = forward_kinematics(chain, q)
        name = G.links[-1]
        c_W = X[u._frame_of[name]] @ np.append(G.meshes[name].convex_hull.centroid, 1.0)
        n = np.array([0.0, 0.0, 1.0])
        inside = Hyp(c_W[:3] - 0.01 * n, n, 0.0)  # its obstacle side is in the arm at q
        outside = Hyp(np.array([50.0, 0.0, 0.0]), n, 0.5)
        worse = Hyp(np.array([60.0, 0.0, 0.0]), n, 5.0)  # not tied
        X = free_poses([link_poses(chain, u._frame_of, q)], None)
        kept = plausible([inside, outside, worse], G.halfspaces, X)
        assert kept == [outside]
        # nothing known free: the ties as ranked
        assert plausible([inside, outside, worse], G.halfspaces,
                         free_poses([], None)) == [inside, outside]
        # every tie ruled out: the best alone, never nothing
        assert plausible([inside], G.halfspaces, X) == [inside]
    finally:
        env.close()


def test_true_contact_side_is_never_in_the_free_trail():
    """The premise, on PyBullet's own contacts: the obstacle side of the true contact point
    lies in no configuration the arm passed with the detector quiet, nor at the goal."""
    env, u = _env()
    try:
        n_checked = 0
        for seed in range(12):
            _, info = env.reset(seed=seed)
            tc = u.true_contact
            if not tc or not info["in_contact"]:
                continue
            X = free_poses(u.episode.trail_X, u.episode.goal_X)
            assert len(X) == len(u.episode.trail) + 1 > 5
            n = np.asarray(tc["n_W"], float)
            P = np.array([tc["p_W"] + d * n for d in DEPTHS])
            assert not inside_arm(u.geometry.halfspaces, X, P).any()
            # and the observation shows a hypothesis that passes the same test
            h = u.last_hypothesis
            hn = h.normal_world / np.linalg.norm(h.normal_world)
            Ph = np.array([h.point_world + d * hn for d in DEPTHS])
            blocked = inside_arm(u.geometry.halfspaces, X, Ph)
            ties = [x for x in u.last_estimate.hypotheses
                    if x.residual <= u.last_estimate.hypotheses[0].residual + 1.0]
            assert not blocked.any() or len(ties) == 1 or h is ties[0]
            n_checked += 1
        assert n_checked >= 8
    finally:
        env.close()
