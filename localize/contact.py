"""Contact models: generator wrenches per surface triangle, in the link (body) frame.

Every admissible contact wrench of a feature is a non-negative combination of its generators
(paper §2, Table 2; docs/DESIGN.md §3.2), so a hypothesis fit is an NNLS problem. Generators are
configuration independent: computed once per mesh, then mapped per query through the link's
wrench-to-torque matrix. A wrench is ``(f, m)``: force (N) and moment about the frame origin
(N·m); the force is the environment pushing on the link.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MODELS = ("frictionless", "friction", "soft")


@dataclass(frozen=True)
class ContactModel:
    """Which wrenches one contact can transmit.

    kind: 'frictionless' (normal force only), 'friction' (Coulomb cone, coefficient ``mu``,
    linearized by ``edges`` generators circumscribing it so the physical cone is contained),
    'soft' (friction plus a torsional moment about the normal up to ``torsion`` × normal
    force; ``torsion`` in m).
    """

    kind: str = "friction"
    mu: float = 0.5
    edges: int = 8
    torsion: float = 0.01

    def __post_init__(self) -> None:
        if self.kind not in MODELS:
            raise ValueError(f"contact model must be one of {MODELS}, got {self.kind!r}")
        if self.kind != "frictionless":
            if not (np.isfinite(self.mu) and self.mu > 0):
                raise ValueError(f"friction coefficient must be positive, got {self.mu}")
            if int(self.edges) < 3:
                raise ValueError(f"a linearized cone needs >= 3 edges, got {self.edges}")
        if self.kind == "soft" and not (np.isfinite(self.torsion) and self.torsion > 0):
            raise ValueError(f"torsional friction must be positive, got {self.torsion}")

    @property
    def n_directions(self) -> int:
        """Force directions per point: 1 frictionless, ``edges`` with friction."""
        return 1 if self.kind == "frictionless" else int(self.edges)


def tangent_basis(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents (F, 3) each, orthonormal to unit ``normals`` (F, 3)."""
    a = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(normals, a)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(normals, t1)


def cone_directions(normals: np.ndarray, model: ContactModel) -> np.ndarray:
    """Edge directions (F, m, 3) of the linearized cone at outward ``normals`` (F, 3).

    Each edge has unit inward normal component (so ``-n·d = 1``); the polygon circumscribes
    the Coulomb cone: its tangential radius is ``mu / cos(pi/m)``.
    """
    inward = -normals[:, None, :]
    if model.kind == "frictionless":
        return inward.copy()
    m = int(model.edges)
    t1, t2 = tangent_basis(normals)
    th = 2.0 * np.pi * np.arange(m) / m
    radius = model.mu / np.cos(np.pi / m)
    tang = np.cos(th)[None, :, None] * t1[:, None, :] + np.sin(th)[None, :, None] * t2[:, None, :]
    return inward + radius * tang


def point_generators(
    points: np.ndarray, normals: np.ndarray, model: ContactModel
) -> np.ndarray:
    """Generators (F, P*m*s, 6) of contacts at the corner ``points`` (F, P, 3) of features.

    A feature's admissible wrenches are the cone over (corner × cone edge × torsion sign);
    ``s`` is 2 for 'soft' (±torsion) and 1 otherwise. Column order: corner-major, then edge,
    then torsion sign.
    """
    d = cone_directions(normals, model)  # (F, m, 3)
    F, P = points.shape[:2]
    m = d.shape[1]
    force = np.broadcast_to(d[:, None, :, :], (F, P, m, 3))
    moment = np.cross(points[:, :, None, :], force)
    g = np.concatenate([force, moment], axis=-1)  # (F, P, m, 6)
    if model.kind == "soft":
        tw = model.torsion * normals[:, None, None, :]
        g_plus = g.copy()
        g_plus[..., 3:] += tw
        g_minus = g.copy()
        g_minus[..., 3:] -= tw
        g = np.stack([g_plus, g_minus], axis=3)  # (F, P, m, 2, 6)
    return np.ascontiguousarray(g.reshape(F, -1, 6))
