"""Compiled rigid-body dynamics of a fixed-base arm: the joint-space mass matrix ``M(q)`` and
the bias torque ``h(q, q̇) = C(q, q̇) q̇ + g(q)``, without a PyBullet call.

The kinematics are the URDF's (:func:`touchloc.localize.urdf.load_urdf`); the inertials are
what PyBullet holds for a loaded body (``getDynamicsInfo``: mass, principal moments and the
inertial frame in the URDF link frame; :meth:`RigidBodyModel.with_inertials` reads them again
after a change, or from a body with perturbed inertials), so the model computes what PyBullet's
``calculateMassMatrix`` and ``calculateInverseDynamics`` compute for that body
(tests/test_dynamics.py checks it to 1e-9), in one compiled call instead of two PyBullet
calls that each convert their lists.

Algorithms: recursive Newton-Euler for ``h`` (q̈ = 0, gravity as a base acceleration) and the
composite-rigid-body algorithm for ``M``, both with spatial vectors (angular; linear) in the
base frame B about its origin, so the recursions need no frame changes. Links are indexed as
PyBullet indexes them (parents before children); joint vectors run over the movable joints.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numba import njit

from touchloc.localize.urdf import FIXED, REVOLUTE, load_urdf

__all__ = ["RigidBodyModel", "mass_and_bias", "pybullet_inertials"]


@dataclass(frozen=True)
class RigidBodyModel:
    """A fixed-base arm's rigid bodies, ``L`` links by PyBullet link index, ``n`` movable joints.

    ``parent`` (L,) parent link index (-1: the base); ``X_PJ`` (L, 4, 4) the joint frame (= the
    link frame at q = 0) in the parent's link frame; ``joint_type`` (L,) FIXED / REVOLUTE /
    PRISMATIC; ``axis_J`` (L, 3) unit joint axis in the joint frame; ``dof`` (L,) index into q
    (-1: fixed); ``mass`` (L,) kg; ``com_L`` (L, 3) m, centre of mass in the link frame;
    ``I_L`` (L, 3, 3) kg·m², rotational inertia about the centre of mass in link axes;
    ``g_B`` (3,) m/s², gravity in the base frame.
    """

    parent: np.ndarray
    X_PJ: np.ndarray
    joint_type: np.ndarray
    axis_J: np.ndarray
    dof: np.ndarray
    mass: np.ndarray
    com_L: np.ndarray
    I_L: np.ndarray
    g_B: np.ndarray

    @property
    def n_links(self) -> int:
        return int(self.parent.shape[0])

    @property
    def n_dof(self) -> int:
        return int((self.dof >= 0).sum())

    @classmethod
    def from_body(cls, client, body: int, urdf: str | Path,
                  g_B: tuple[float, float, float] | np.ndarray) -> RigidBodyModel:
        """The model of PyBullet ``body`` (loaded from ``urdf`` with a fixed base) in
        ``client`` (a :class:`~touchloc.envs.sim.Client`): the URDF's joints, the inertials
        PyBullet holds now; ``g_B`` (3,) m/s² gravity in the body's base frame."""
        chain = load_urdf(urdf)[1]
        n_links = client.getNumJoints(body)
        names = [client.getJointInfo(body, j)[12].decode() for j in range(n_links)]
        pb_of = {name: j for j, name in enumerate(names)}
        base = client.getBodyInfo(body)[0].decode()
        parent = np.empty(n_links, np.int64)
        X_PJ = np.empty((n_links, 4, 4))
        jtype = np.empty(n_links, np.int64)
        axis = np.empty((n_links, 3))
        dof = np.full(n_links, -1, np.int64)
        n = 0
        for j, name in enumerate(names):
            ci = chain.link_index(name)
            pname = chain.link_names[chain.parent[ci]]
            parent[j] = -1 if pname == base else pb_of[pname]
            if parent[j] >= j:
                raise ValueError(f"{urdf}: link {name!r} comes before its parent {pname!r}")
            X_PJ[j] = chain.X_PJ[ci]
            jtype[j] = chain.joint_type[ci]
            axis[j] = chain.axis_J[ci]
            if jtype[j] != FIXED:
                dof[j] = n
                n += 1
        mass, com, inertia = pybullet_inertials(client, body)
        return cls(parent, X_PJ, jtype, axis, dof, mass, com, inertia,
                   np.asarray(g_B, float).copy())

    def with_inertials(self, client, body: int) -> RigidBodyModel:
        """This model with the inertials PyBullet holds now for ``body`` (same joints), e.g.
        after ``changeDynamics`` or for a body loaded from the same URDF with other
        inertials."""
        mass, com, inertia = pybullet_inertials(client, body)
        return replace(self, mass=mass, com_L=com, I_L=inertia)

    def __post_init__(self) -> None:
        L = self.parent.shape[0]
        ints = np.stack([self.parent, self.joint_type, self.dof], axis=1).astype(np.int64)
        reals = np.concatenate([
            np.asarray(self.X_PJ, float)[:, :3, :].reshape(L, 12), np.asarray(self.axis_J, float),
            np.asarray(self.mass, float)[:, None], np.asarray(self.com_L, float),
            np.asarray(self.I_L, float).reshape(L, 9)], axis=1)
        object.__setattr__(self, "_packed", (np.ascontiguousarray(ints),
                                             np.ascontiguousarray(reals),
                                             np.ascontiguousarray(self.g_B, dtype=float)))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What :func:`mass_and_bias` takes after ``q, qd``: per link (parent, joint type,
        dof) (L, 3) int, (X_PJ's top three rows, axis_J, mass, com_L, I_L) (L, 28) float,
        and g_B (3,)."""
        return self._packed

    def dynamics(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``M(q)`` (n, n) kg·m² and ``h(q, q̇)`` (n,) N·m at ``q`` (n,) rad, ``qd`` (n,)
        rad/s (one compiled call; bind :meth:`arrays` once in a loop)."""
        return mass_and_bias(np.asarray(q, float), np.asarray(qd, float), *self.arrays())


def pybullet_inertials(client, body: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What PyBullet holds for ``body``'s links, by link index: mass (L,) kg, centre of mass
    (L, 3) m in the URDF link frame, rotational inertia about it (L, 3, 3) kg·m² in link axes
    (its principal moments rotated by the inertial frame's orientation)."""
    n = client.getNumJoints(body)
    mass = np.empty(n)
    com = np.empty((n, 3))
    inertia = np.empty((n, 3, 3))
    for j in range(n):
        info = client.getDynamicsInfo(body, j)
        R = np.array(client.getMatrixFromQuaternion(info[4]), float).reshape(3, 3)
        mass[j] = info[0]
        com[j] = info[3]
        inertia[j] = R @ np.diag(np.asarray(info[2], float)) @ R.T
    return mass, com, inertia


@njit(cache=True, inline="always")
def _apply_inertia(m, hv, Ib, V, out):
    """``out`` (6,) = the spatial inertia (mass ``m``, first moment ``hv`` = m c (3,), rotational
    inertia ``Ib`` (3, 3) about the base origin) times the spatial vector ``V`` (6,)."""
    w0, w1, w2, v0, v1, v2 = V[0], V[1], V[2], V[3], V[4], V[5]
    h0, h1, h2 = hv[0], hv[1], hv[2]
    for r in range(3):
        out[r] = Ib[r, 0] * w0 + Ib[r, 1] * w1 + Ib[r, 2] * w2
    # top: Ib ω + h × v; bottom: m v − h × ω
    out[0] += h1 * v2 - h2 * v1
    out[1] += h2 * v0 - h0 * v2
    out[2] += h0 * v1 - h1 * v0
    out[3] = m * v0 - (h1 * w2 - h2 * w1)
    out[4] = m * v1 - (h2 * w0 - h0 * w2)
    out[5] = m * v2 - (h0 * w1 - h1 * w0)


@njit(cache=True)
def mass_and_bias(q, qd, ints, reals, g_B):
    """``(M (n, n), h (n,))`` at ``q``, ``qd`` (n,) of the model whose packed arrays follow
    (:meth:`RigidBodyModel.arrays`)."""
    L = ints.shape[0]
    n = q.shape[0]
    R = np.empty((L, 3, 3))
    p = np.empty((L, 3))
    S = np.zeros((L, 6))
    V = np.zeros((L, 6))
    A = np.zeros((L, 6))
    F = np.zeros((L, 6))
    # each link's spatial inertia about the base origin, as additive parts (composites sum):
    # mass, first moment m c (3,), rotational inertia Ic + m [c]×[c]×ᵀ (3, 3)
    Cm = np.empty(L)
    Ch = np.empty((L, 3))
    CI = np.empty((L, 3, 3))
    Rj = np.empty((3, 3))
    Rq = np.empty((3, 3))
    T = np.empty((3, 3))
    IV = np.empty(6)
    for i in range(L):
        par, k = ints[i, 0], ints[i, 2]
        X = reals[i]  # X_PJ rows at 0:12 (x[4 r + c]), axis 12:15, mass 15, com 16:19, I 19:28
        a0, a1, a2 = X[12], X[13], X[14]
        pj0, pj1, pj2 = X[3], X[7], X[11]
        revolute = k >= 0 and ints[i, 1] == REVOLUTE
        if revolute:
            # Rodrigues: I + s K + (1 − c) K K, K = [a]×
            s, c = np.sin(q[k]), np.cos(q[k])
            t = 1.0 - c
            Rq[0, 0] = c + t * a0 * a0
            Rq[0, 1] = t * a0 * a1 - s * a2
            Rq[0, 2] = t * a0 * a2 + s * a1
            Rq[1, 0] = t * a0 * a1 + s * a2
            Rq[1, 1] = c + t * a1 * a1
            Rq[1, 2] = t * a1 * a2 - s * a0
            Rq[2, 0] = t * a0 * a2 - s * a1
            Rq[2, 1] = t * a1 * a2 + s * a0
            Rq[2, 2] = c + t * a2 * a2
            for r in range(3):
                for col in range(3):
                    Rj[r, col] = (X[4 * r] * Rq[0, col] + X[4 * r + 1] * Rq[1, col]
                                  + X[4 * r + 2] * Rq[2, col])
        else:
            for r in range(3):
                for col in range(3):
                    Rj[r, col] = X[4 * r + col]
            if k >= 0:  # prismatic: along the axis, in the parent frame
                x = q[k]
                pj0 += x * (Rj[0, 0] * a0 + Rj[0, 1] * a1 + Rj[0, 2] * a2)
                pj1 += x * (Rj[1, 0] * a0 + Rj[1, 1] * a1 + Rj[1, 2] * a2)
                pj2 += x * (Rj[2, 0] * a0 + Rj[2, 1] * a1 + Rj[2, 2] * a2)
        if par < 0:
            for r in range(3):
                for col in range(3):
                    R[i, r, col] = Rj[r, col]
            p[i, 0], p[i, 1], p[i, 2] = pj0, pj1, pj2
        else:
            for r in range(3):
                for col in range(3):
                    R[i, r, col] = (R[par, r, 0] * Rj[0, col] + R[par, r, 1] * Rj[1, col]
                                    + R[par, r, 2] * Rj[2, col])
                p[i, r] = (R[par, r, 0] * pj0 + R[par, r, 1] * pj1 + R[par, r, 2] * pj2
                           + p[par, r])
        # inertia in base axes about the base origin
        m = X[15]
        c0 = R[i, 0, 0] * X[16] + R[i, 0, 1] * X[17] + R[i, 0, 2] * X[18] + p[i, 0]
        c1 = R[i, 1, 0] * X[16] + R[i, 1, 1] * X[17] + R[i, 1, 2] * X[18] + p[i, 1]
        c2 = R[i, 2, 0] * X[16] + R[i, 2, 1] * X[17] + R[i, 2, 2] * X[18] + p[i, 2]
        for r in range(3):
            for col in range(3):
                T[r, col] = (R[i, r, 0] * X[19 + col] + R[i, r, 1] * X[22 + col]
                             + R[i, r, 2] * X[25 + col])
        for r in range(3):
            for col in range(3):
                CI[i, r, col] = (T[r, 0] * R[i, col, 0] + T[r, 1] * R[i, col, 1]
                                 + T[r, 2] * R[i, col, 2])
        cc = c0 * c0 + c1 * c1 + c2 * c2
        CI[i, 0, 0] += m * (cc - c0 * c0)
        CI[i, 1, 1] += m * (cc - c1 * c1)
        CI[i, 2, 2] += m * (cc - c2 * c2)
        CI[i, 0, 1] -= m * c0 * c1
        CI[i, 1, 0] -= m * c0 * c1
        CI[i, 0, 2] -= m * c0 * c2
        CI[i, 2, 0] -= m * c0 * c2
        CI[i, 1, 2] -= m * c1 * c2
        CI[i, 2, 1] -= m * c1 * c2
        Cm[i] = m
        Ch[i, 0], Ch[i, 1], Ch[i, 2] = m * c0, m * c1, m * c2
        # velocity V and acceleration A (q̈ = 0; the base accelerates up against gravity)
        for d in range(6):
            if par >= 0:
                V[i, d] = V[par, d]
                A[i, d] = A[par, d]
            else:
                V[i, d] = 0.0
                A[i, d] = -g_B[d - 3] if d >= 3 else 0.0
        if k >= 0:
            z0 = R[i, 0, 0] * a0 + R[i, 0, 1] * a1 + R[i, 0, 2] * a2
            z1 = R[i, 1, 0] * a0 + R[i, 1, 1] * a1 + R[i, 1, 2] * a2
            z2 = R[i, 2, 0] * a0 + R[i, 2, 1] * a1 + R[i, 2, 2] * a2
            if revolute:  # (z; o × z) with o the joint's origin
                S[i, 0], S[i, 1], S[i, 2] = z0, z1, z2
                o0, o1, o2 = p[i, 0], p[i, 1], p[i, 2]
                S[i, 3] = o1 * z2 - o2 * z1
                S[i, 4] = o2 * z0 - o0 * z2
                S[i, 5] = o0 * z1 - o1 * z0
            else:
                S[i, 3], S[i, 4], S[i, 5] = z0, z1, z2
            u = qd[k]
            for d in range(6):
                V[i, d] += S[i, d] * u
            # A += V ×ₘ (S u)
            w0, w1, w2, v0, v1, v2 = V[i, 0], V[i, 1], V[i, 2], V[i, 3], V[i, 4], V[i, 5]
            m0, m1, m2 = S[i, 0] * u, S[i, 1] * u, S[i, 2] * u
            n0, n1, n2 = S[i, 3] * u, S[i, 4] * u, S[i, 5] * u
            A[i, 0] += w1 * m2 - w2 * m1
            A[i, 1] += w2 * m0 - w0 * m2
            A[i, 2] += w0 * m1 - w1 * m0
            A[i, 3] += w1 * n2 - w2 * n1 + v1 * m2 - v2 * m1
            A[i, 4] += w2 * n0 - w0 * n2 + v2 * m0 - v0 * m2
            A[i, 5] += w0 * n1 - w1 * n0 + v0 * m1 - v1 * m0
        # F = I A + V ×f (I V)
        _apply_inertia(m, Ch[i], CI[i], A[i], F[i])
        _apply_inertia(m, Ch[i], CI[i], V[i], IV)
        w0, w1, w2, v0, v1, v2 = V[i, 0], V[i, 1], V[i, 2], V[i, 3], V[i, 4], V[i, 5]
        F[i, 0] += w1 * IV[2] - w2 * IV[1] + v1 * IV[5] - v2 * IV[4]
        F[i, 1] += w2 * IV[0] - w0 * IV[2] + v2 * IV[3] - v0 * IV[5]
        F[i, 2] += w0 * IV[1] - w1 * IV[0] + v0 * IV[4] - v1 * IV[3]
        F[i, 3] += w1 * IV[5] - w2 * IV[4]
        F[i, 4] += w2 * IV[3] - w0 * IV[5]
        F[i, 5] += w0 * IV[4] - w1 * IV[3]
    # backward: joint torques of the bias forces; composite inertias
    h = np.zeros(n)
    for i in range(L - 1, -1, -1):
        par = ints[i, 0]
        if ints[i, 2] >= 0:
            acc = 0.0
            for d in range(6):
                acc += S[i, d] * F[i, d]
            h[ints[i, 2]] = acc
        if par >= 0:
            for d in range(6):
                F[par, d] += F[i, d]
            Cm[par] += Cm[i]
            for r in range(3):
                Ch[par, r] += Ch[i, r]
                for col in range(3):
                    CI[par, r, col] += CI[i, r, col]
    # M[k(i), k(j)] = S_jᵀ (I^C_i S_i) for every joint j at or above link i
    M = np.zeros((n, n))
    for i in range(L):
        k = ints[i, 2]
        if k < 0:
            continue
        _apply_inertia(Cm[i], Ch[i], CI[i], S[i], IV)
        j = i
        while j >= 0:
            kj = ints[j, 2]
            if kj >= 0:
                acc = 0.0
                for d in range(6):
                    acc += S[j, d] * IV[d]
                M[k, kj] = acc
                M[kj, k] = acc
            j = ints[j, 0]
    return M, h
