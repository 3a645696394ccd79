"""Make contacts: a touchable point of a model's surface, a force in its friction cone, and the
joint torques it causes, with the truth to check a localizer's answer against.

    c = sample_contact(model, np.random.default_rng(0))
    est = Localizer(model).localize(c.q, c.tau)
    est.best.link == c.link

τ is ``J(q, p_W)ᵀ f_W`` from the library's own kinematics (:mod:`kinematics`, tested against
PyBullet's Jacobians), noise-free: add noise to ``c.tau`` to model a sensor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from touchloc.localize.hygiene import cached_buried
from touchloc.localize.kinematics import forward_kinematics, point_jacobian
from touchloc.localize.model import RobotModel

MAX_DRAWS = 1000  # draws of a point and force before giving up on a link


@dataclass
class Contact:
    """One single-point contact and the joint torques it causes (world frame W).

    q (n,) rad joint positions; tau (n,) N·m joint torques ``J(q, p_W)ᵀ f_W``; link the link
    touched and body the body (the model's rigid group of links) holding it; face the face
    index within the body; p_W (3,) m the contact point; n_W (3,) the surface's outward unit
    normal there; f_W (3,) N the force the obstacle applies (pointing into the surface).
    """

    q: np.ndarray
    tau: np.ndarray
    link: str
    body: str
    face: int
    p_W: np.ndarray
    n_W: np.ndarray
    f_W: np.ndarray


def joint_ranges(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper joint positions (n,) each: the URDF's limits, ±π where there is none."""
    lo = np.where(np.isfinite(model.chain.lower), model.chain.lower, -np.pi)
    hi = np.where(np.isfinite(model.chain.upper), model.chain.upper, np.pi)
    return lo, hi


def occluded(triangles: np.ndarray, p: np.ndarray, d: np.ndarray, skip: int = -1,
             eps: float = 1e-9) -> bool:
    """Does the ray from point ``p`` (3,) along direction ``d`` (3,) (m, one frame with
    ``triangles`` (F, 3, 3)) hit a triangle other than ``skip`` beyond ``eps`` m? Möller–Trumbore,
    vectorized over the triangles."""
    d = np.asarray(d, float) / max(float(np.linalg.norm(d)), 1e-300)
    e1 = triangles[:, 1] - triangles[:, 0]
    e2 = triangles[:, 2] - triangles[:, 0]
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - triangles[:, 0]
    u = inv * np.einsum("ij,ij->i", s, h)
    qv = np.cross(s, e1)
    v = inv * (qv @ d)
    t = inv * np.einsum("ij,ij->i", e2, qv)
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > eps)
    if 0 <= skip < len(hit):
        hit[skip] = False
    return bool(hit.any())


def touchable_faces(model: RobotModel, body: int) -> np.ndarray:
    """Face indices (k,) of body ``body`` that a contact can touch: finite, not degenerate,
    and not buried inside another part of the body (:mod:`hygiene`, cached on disk)."""
    b = model.bodies[body]
    ok = (np.isfinite(b.triangles).all(axis=(1, 2)) & np.isfinite(b.normals).all(axis=1)
          & (b.areas > 0))
    if b.n_faces:
        ok &= ~cached_buried(b.triangles, b.normals)
    return np.flatnonzero(ok)


def sample_contact(model: RobotModel, rng: np.random.Generator, *, link: str | None = None,
                   friction: float = 0.5, force: tuple[float, float] = (5.0, 30.0),
                   q: np.ndarray | None = None) -> Contact:
    """A random touchable contact on ``model`` and its torques.

    :param model: the robot.
    :param rng: the random generator (the only source of randomness).
    :param link: the link to touch; default a body drawn uniformly, then a point uniform by
        area over its touchable faces (:func:`touchable_faces`). Draws whose force's line of
        action crosses the body before reaching the point (:func:`occluded`: no obstacle
        can push there) are redrawn.
    :param friction: Coulomb μ: the force's tangential part is at most μ times its normal
        part (uniform over the cone's disc; 0 for a push along the normal).
    :param force: (min, max) N of the force's magnitude, drawn uniformly.
    :param q: joint positions (n,) rad; default uniform within :func:`joint_ranges`.
    :returns: a :class:`Contact`. Raises ``ValueError`` for an unknown or static ``link``, a
        link without touchable faces (or none reachable in ``MAX_DRAWS`` draws), a negative
        friction, an empty force range or a ``q`` of the wrong shape.
    """
    if not (np.isfinite(friction) and friction >= 0):
        raise ValueError(f"friction must be finite and >= 0, got {friction}")
    f_lo, f_hi = (float(v) for v in force)
    if not 0 <= f_lo <= f_hi:
        raise ValueError(f"force must be (min, max) N with 0 <= min <= max, got {force}")
    if link is None:
        bi = int(rng.integers(len(model.bodies)))
    else:
        bi = model.body_index(link)
    b = model.bodies[bi]
    faces = touchable_faces(model, bi)
    if link is not None:
        faces = faces[np.asarray(b.links)[b.face_link[faces]] == link]
    if not len(faces):
        raise ValueError(f"no touchable faces on {link or b.name!r}")
    cdf = np.cumsum(b.areas[faces])
    for _ in range(MAX_DRAWS):
        f = int(faces[min(np.searchsorted(cdf, rng.random() * cdf[-1]), len(faces) - 1)])
        u, v = rng.random(2)
        if u + v > 1:
            u, v = 1 - u, 1 - v
        T = b.triangles[f]
        p_B = T[0] + u * (T[1] - T[0]) + v * (T[2] - T[0])
        n_B = b.normals[f]
        # tangent basis, then a force inside the cone: -n plus a tangential part of length ≤ μ
        a = np.array([1.0, 0, 0]) if abs(n_B[0]) < 0.9 else np.array([0, 1.0, 0])
        t1 = np.cross(n_B, a)
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n_B, t1)
        ang, rad = rng.uniform(0, 2 * np.pi), friction * np.sqrt(rng.random())
        f_B = -n_B + rad * (np.cos(ang) * t1 + np.sin(ang) * t2)
        f_B *= rng.uniform(f_lo, f_hi) / np.linalg.norm(f_B)
        if not occluded(b.triangles, p_B, -f_B, skip=f):
            break
    else:
        raise ValueError(f"no contact on {link or b.name!r} that an obstacle can reach")
    if q is None:
        q = rng.uniform(*joint_ranges(model))
    q = np.asarray(q, dtype=float).copy()
    if q.shape != (model.n_joints,):
        raise ValueError(f"q must have shape ({model.n_joints},), got {q.shape}")
    X = forward_kinematics(model.chain, q)
    R, o = X[b.root, :3, :3], X[b.root, :3, 3]
    p_W, n_W, f_W = R @ p_B + o, R @ n_B, R @ f_B
    tau = point_jacobian(model.chain, X, b.root, p_W).T @ f_W
    return Contact(q=q, tau=tau, link=b.links[b.face_link[f]], body=b.name, face=f, p_W=p_W,
                   n_W=n_W, f_W=f_W)
