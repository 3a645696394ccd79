"""Known free space: where the arm has been without touching anything, no obstacle can be.

A single τ often leaves exact ties: on a link with few joints, every point of a curve of its
surface explains τ equally well (a family), and the residual cannot choose. The robot knows
more than τ, though: the configurations it passed through while the detector was quiet, and
the goal it was sent to (a task's goal is free). An obstacle touched at ``p_W`` with outward
normal ``n_W`` (pointing into the obstacle) occupies the points just beyond the surface,
``p_W + d n_W`` for small depths ``d``; a hypothesis for which one of them lies inside the
arm at a known free configuration is impossible. :func:`plausible` drops those from the ties.

The arm's volume is that of its collision pieces' convex hulls (what a simulator collides a
moving body with), as half-spaces in link frames (:func:`hull_halfspaces`); the link poses of
a configuration come from the model's own kinematics (:func:`link_poses`), no simulator.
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
TRAIL_STEP = 0.02  # rad (max over joints) between kept configurations of a free trail
TRAIL_MAX = 256  # configurations of a trail kept (the latest)


def hull_halfspaces(pieces) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """Per convex hull in ``pieces`` (trimesh meshes, link frame): its half-spaces
    ``N x <= d`` (N (k, 3), d (k,)) and a bounding sphere (centre (3,), radius m)."""
    out = []
    for h in pieces:
        V = np.asarray(h.vertices, float)
        N = np.asarray(h.face_normals, float)
        d = np.einsum("ij,ij->i", N, V[h.faces[:, 0]])
        c = 0.5 * (V.min(axis=0) + V.max(axis=0))
        out.append((N, d, c, float(np.linalg.norm(V - c, axis=1).max())))
    return out


def link_poses(chain, frames: dict[str, int], q: np.ndarray) -> np.ndarray:
    """Poses X_WL (L, 4, 4) at q (n,) of the links named by ``frames`` (link name → index in
    ``chain``), in its order."""
    X = forward_kinematics(chain, np.asarray(q, float))
    return np.stack([X[i] for i in frames.values()])


def inside_arm(halfspaces: dict[str, list], X: np.ndarray, points_W: np.ndarray,
               tol: float = INSIDE_TOL) -> np.ndarray:
    """(P,) bool: is world point ``points_W[i]`` (P, 3) m inside the arm (any link's hull,
    deeper than ``tol``) in any of the configurations whose link poses X (C, L, 4, 4) are
    given (links in the order of ``halfspaces``, as :func:`link_poses` makes them)?"""
    P = np.asarray(points_W, float).reshape(-1, 3)
    X = np.asarray(X, float).reshape(-1, len(halfspaces), 4, 4)
    hit = np.zeros(len(P), bool)
    for k, hulls in enumerate(halfspaces.values()):
        R, t = X[:, k, :3, :3], X[:, k, :3, 3]
        p_L = np.einsum("cji,cpj->cpi", R, P[None, :, :] - t[:, None, :])  # R^T (p - t)
        for N, d, c, r in hulls:
            # only the (configuration, point) pairs inside the hull's bounding sphere
            near = np.flatnonzero(((p_L - c) ** 2).sum(axis=2).ravel() <= r * r)
            if len(near):
                inside = ((p_L.reshape(-1, 3)[near] @ N.T - d) <= -tol).all(axis=1)
                hit[near[inside] % len(P)] = True
    return hit


def extend_trail(trail: list[np.ndarray], trail_X: list[np.ndarray], chain,
                 frames: dict[str, int], Q, step: float = TRAIL_STEP) -> None:
    """Append to ``trail`` the configurations of ``Q`` (k, n) that are more than ``step`` rad
    (max over joints) from the last one kept, and their link poses to ``trail_X``, once
    each; keep the latest TRAIL_MAX."""
    for q in np.atleast_2d(np.asarray(Q, float)):
        if not trail or np.abs(q - trail[-1]).max() > step:
            trail.append(q.copy())
            trail_X.append(link_poses(chain, frames, q))
    del trail[:-TRAIL_MAX], trail_X[:-TRAIL_MAX]


def free_poses(trail: list[np.ndarray], goal: np.ndarray | None) -> np.ndarray:
    """(C, L, 4, 4) link poses known free: those of the ``trail`` of configurations the arm
    moved through while the detector was quiet (each (L, 4, 4)), and the ``goal``'s."""
    X = list(trail) + ([goal] if goal is not None else [])
    return np.array(X) if X else np.zeros((0, 0, 4, 4))


def plausible(hyps: list, halfspaces: dict[str, list], X_free: np.ndarray,
              band: float = TIE_BAND, depths=DEPTHS) -> list:
    """The hypotheses tied with the best (residual within ``band`` of it), in rank order,
    whose obstacle side (``p + d n`` for each of ``depths``) is inside the arm in none of the
    known free configurations (link poses X_free (C, L, 4, 4), :func:`free_poses`). Never
    empty: if every tie is ruled out (the free space is only approximate), the best alone."""
    if not hyps:
        return []
    r0 = hyps[0].residual
    tied = [h for h in hyps if h.residual <= r0 + band]
    if len(X_free) == 0:
        return tied
    pts = []
    for h in tied:
        n = np.asarray(h.normal_world, float)
        n = n / max(float(np.linalg.norm(n)), 1e-12)
        pts.extend(np.asarray(h.point_world, float) + d * n for d in depths)
    blocked = inside_arm(halfspaces, X_free, np.array(pts))
    blocked = blocked.reshape(len(tied), len(depths)).any(axis=1)
    keep = [h for h, b in zip(tied, blocked) if not b]
    return keep or tied[:1]
