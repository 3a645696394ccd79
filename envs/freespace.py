"""Known free space: where the arm has been without touching anything, no obstacle can be.

A single τ often leaves exact ties: on a link with few joints, every point of a curve of its
surface explains τ equally well (a family), and the residual cannot choose. The robot knows
more than τ, though: the configurations it passed through while the detector was quiet, and
the goal it was sent to (a task's goal is free). An obstacle touched at ``p_W`` with outward
normal ``n_W`` (pointing into the obstacle) occupies the points just beyond the surface,
``p_W + d n_W`` for small depths ``d``; a hypothesis for which one of them lies inside the
arm at a known free configuration is impossible. :func:`plausible` drops those from the ties.

The arm's volume is that of its collision pieces' convex hulls (what PyBullet collides a
moving body with, :class:`~touchloc.envs.task.ArmGeometry`), as half-spaces in link frames.
"""

from __future__ import annotations

import numpy as np

from touchloc.localize.kinematics import forward_kinematics

#: depths (m) beyond the surface that an obstacle touched there surely occupies (the
#: smallest obstacles are 4 cm; the contact's own penetration is about a millimetre)
DEPTHS = (0.01, 0.03)
#: residual margin (whitened, squared) within which hypotheses count as tied with the best
TIE_BAND = 1.0
#: a point counts as inside a hull only this far (m) behind every face of it
INSIDE_TOL = 1e-3


def hull_halfspaces(pieces) -> list[tuple[np.ndarray, np.ndarray]]:
    """Half-spaces ``N x <= d`` (N (k, 3), d (k,)) of each convex hull in ``pieces``
    (trimesh meshes, link frame)."""
    out = []
    for h in pieces:
        N = np.asarray(h.face_normals, float)
        d = np.einsum("ij,ij->i", N, np.asarray(h.vertices, float)[h.faces[:, 0]])
        out.append((N, d))
    return out


def inside_arm(halfspaces: dict[str, list], frames: dict[str, int], chain, Q: np.ndarray,
               points_W: np.ndarray, tol: float = INSIDE_TOL) -> np.ndarray:
    """(P,) bool: is world point ``points_W[i]`` (P, 3) m inside the arm (any link's hull,
    deeper than ``tol``) at any configuration of ``Q`` (C, n)? ``frames``: link name → its
    index in ``chain`` (the frame the hulls are in)."""
    P = np.asarray(points_W, float).reshape(-1, 3)
    hit = np.zeros(len(P), bool)
    for q in np.atleast_2d(Q):
        X = forward_kinematics(chain, q)
        for name, hulls in halfspaces.items():
            T = X[frames[name]]
            p_L = (P - T[:3, 3]) @ T[:3, :3]  # R^T (p - t), row-wise
            for N, d in hulls:
                hit |= (p_L @ N.T - d <= -tol).all(axis=1)
    return hit


def free_configurations(trail: list[np.ndarray], goal: np.ndarray | None) -> np.ndarray:
    """(C, n) configurations known free: the ``trail`` the arm moved through while the
    detector was quiet, and the ``goal``."""
    Q = [np.asarray(q, float) for q in trail]
    if goal is not None:
        Q.append(np.asarray(goal, float))
    return np.array(Q)


def plausible(hyps: list, halfspaces: dict[str, list], frames: dict[str, int], chain,
              Q_free: np.ndarray, band: float = TIE_BAND, depths=DEPTHS) -> list:
    """The hypotheses tied with the best (residual within ``band`` of it), in rank order,
    whose obstacle side (``p + d n`` for each of ``depths``) is in no known free
    configuration ``Q_free`` (C, n). Never empty: if every tie is ruled out (the free space
    is only approximate), the best alone."""
    if not hyps:
        return []
    r0 = hyps[0].residual
    tied = [h for h in hyps if h.residual <= r0 + band]
    if len(Q_free) == 0:
        return tied
    pts = []
    for h in tied:
        n = np.asarray(h.normal_world, float)
        n = n / max(float(np.linalg.norm(n)), 1e-12)
        pts.extend(np.asarray(h.point_world, float) + d * n for d in depths)
    blocked = inside_arm(halfspaces, frames, chain, Q_free, np.array(pts))
    blocked = blocked.reshape(len(tied), len(depths)).any(axis=1)
    keep = [h for h, b in zip(tied, blocked) if not b]
    return keep or tied[:1]
