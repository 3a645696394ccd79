"""Forward kinematics and the wrench-to-torque map, vectorized numpy (no simulator).

A batch of configurations ``q`` (B, n) gives link poses ``X_WL`` (B, L, 4, 4); a single
``q`` (n,) gives (L, 4, 4). Units: rad for revolute joints, m for prismatic.
"""

from __future__ import annotations

import numpy as np

from touchloc.localize.urdf import REVOLUTE, Chain


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations (B, 3, 3) about unit ``axis`` (3,) by ``angle`` (B,) rad (Rodrigues)."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s = np.sin(angle)[:, None, None]
    c = np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def forward_kinematics(chain: Chain, q: np.ndarray) -> np.ndarray:
    """Link poses ``X_WL`` (L, 4, 4) for q (n,), or (B, L, 4, 4) for q (B, n)."""
    q = np.asarray(q, dtype=float)
    single = q.ndim == 1
    Q = q[None, :] if single else q
    B = Q.shape[0]
    X = np.empty((B, chain.n_links, 4, 4))
    for i in range(chain.n_links):
        T = np.broadcast_to(chain.X_PJ[i], (B, 4, 4)).copy()
        k = chain.q_index[i]
        if k >= 0:
            M = np.tile(np.eye(4), (B, 1, 1))
            if chain.joint_type[i] == REVOLUTE:
                M[:, :3, :3] = _axis_angle(chain.axis_J[i], Q[:, k])
            else:
                M[:, :3, 3] = Q[:, k, None] * chain.axis_J[i]
            T = T @ M
        p = chain.parent[i]
        X[:, i] = T if p < 0 else X[:, p] @ T
    return X[0] if single else X


def joint_axes(chain: Chain, X_WL: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World joint axes ``z_W`` (..., n, 3) and joint origins ``o_W`` (..., n, 3)."""
    c = chain.child_of_joint
    Xc = np.take(X_WL, c, axis=-3)  # (..., n, 4, 4)
    z_W = np.einsum("...ij,...j->...i", Xc[..., :3, :3], chain.axis_J[c])
    o_W = Xc[..., :3, 3]
    return z_W, o_W


def wrench_to_torque(chain: Chain, X_WL: np.ndarray) -> np.ndarray:
    """Per-link maps ``A`` (..., L, n, 6) from a link-frame wrench to joint torques.

    The wrench ``w_L = (f_L, m_L)`` acts on link l, ``f_L`` in N expressed in the link frame and
    ``m_L`` in N·m about the link-frame origin; ``tau = A[l] @ w_L`` (N·m or N). For revolute
    joint j moving l: ``tau_j = f_W · (z_j × (p_WL − o_j)) + m_W · z_j``; prismatic: ``f_W · z_j``.
    Joints that do not move l give zero rows.
    """
    z_W, o_W = joint_axes(chain, X_WL)  # (..., n, 3)
    R_WL = X_WL[..., :, :3, :3]  # (..., L, 3, 3)
    p_WL = X_WL[..., :, :3, 3]  # (..., L, 3)
    lever = p_WL[..., :, None, :] - o_W[..., None, :, :]  # (..., L, n, 3)
    zz = np.broadcast_to(z_W[..., None, :, :], lever.shape)
    rev = chain.joint_type[chain.child_of_joint] == REVOLUTE  # (n,)
    f_row_W = np.where(rev[:, None], np.cross(zz, lever), zz)
    m_row_W = np.where(rev[:, None], zz, 0.0)
    # rows expressed in the link frame: a_L = R_WL^T a_W
    f_row = np.einsum("...lji,...lnj->...lni", R_WL, f_row_W)
    m_row = np.einsum("...lji,...lnj->...lni", R_WL, m_row_W)
    A = np.concatenate([f_row, m_row], axis=-1)
    return A * chain.ancestors[..., None]


def point_jacobian(chain: Chain, X_WL: np.ndarray, link: int, p_W: np.ndarray) -> np.ndarray:
    """Translational Jacobian (3, n) of world point ``p_W`` (3,) fixed to link index ``link``."""
    z_W, o_W = joint_axes(chain, X_WL)
    rev = chain.joint_type[chain.child_of_joint] == REVOLUTE
    J = np.where(rev[:, None], np.cross(z_W, p_W - o_W), z_W).T
    return J * chain.ancestors[link]

