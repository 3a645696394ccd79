"""Buried faces: what the hygiene drops is inside the solid of its body, nothing touchable is
dropped, and noise-free contacts at touchable points of real collision meshes are recovered
exactly (τ from PyBullet's own Jacobian)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
import pytest
import trimesh

from touchloc.localize import Localizer, RobotModel
from touchloc.localize.contact import tangent_basis
from touchloc.localize.hygiene import buried_faces

PYBULLET_ROBOTS = {
    "panda": "franka_panda/panda.urdf",
    "kuka": "kuka_iiwa/model.urdf",
}
#: offsets (m) along the normal at which a touchable point's surroundings must be outside
OFFSETS = (1e-4, 3e-4, 1e-3, 3e-3)


def winding(P: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Generalized winding numbers (P,) of points (P, 3) w.r.t. triangles (K, 3, 3): the
    reference, by brute force (Van Oosterom–Strackee solid angles), independent of hygiene's
    trees."""
    out = np.zeros(len(P))
    for a in range(0, len(P), 256):
        R = T[None, :, :, :] - P[a:a + 256, None, None, :]  # (p, K, 3, 3)
        L = np.linalg.norm(R, axis=-1)
        A, B, C = R[..., 0, :], R[..., 1, :], R[..., 2, :]
        num = np.einsum("pki,pki->pk", A, np.cross(B, C))
        den = (L[..., 0] * L[..., 1] * L[..., 2] + np.einsum("pki,pki->pk", A, B) * L[..., 2]
               + np.einsum("pki,pki->pk", A, C) * L[..., 1]
               + np.einsum("pki,pki->pk", B, C) * L[..., 0])
        out[a:a + 256] = 2.0 * np.arctan2(num, den).sum(axis=1) / (4.0 * np.pi)
    return out


def _soup(*meshes: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    T = np.concatenate([m.vertices[m.faces] for m in meshes])
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    return T, n / np.linalg.norm(n, axis=1, keepdims=True)


def test_shell_inside_another_is_buried_and_the_outer_one_is_not():
    outer = trimesh.creation.box(extents=[0.2, 0.2, 0.2])
    inner = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    T, N = _soup(outer, inner)
    mask = buried_faces(T, N)
    assert not mask[:len(outer.faces)].any()
    assert mask[len(outer.faces):].all()


def test_partly_buried_large_face_is_kept():
    """Two boxes of 12 large triangles crossing each other: every face of each is partly
    inside the other or not at all, so none is dropped, although the centroids of several lie
    inside the other box (a centroid-only test drops those, exposed halves and all)."""
    a = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    b = trimesh.creation.box(extents=[0.1, 0.2, 0.08])
    b.apply_translation([0.05, 0.0, 0.0])
    T, N = _soup(a, b)
    assert not buried_faces(T, N).any()
    q = T[:12].mean(axis=1) + 1e-3 * N[:12]
    in_b = (q[:, 0] > 0.0) & (q[:, 0] < 0.1) & (np.abs(q[:, 1]) < 0.1) & (np.abs(q[:, 2]) < 0.04)
    assert in_b.sum() >= 3


def test_holes_and_inside_out_shells():
    """A sphere with holes still encloses what is inside it; an inside-out closed shell is a
    solid all the same (a sealed cavity cannot be reached), and alone buries nothing."""
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.1)
    holed = trimesh.Trimesh(sphere.vertices,
                            np.delete(sphere.faces, np.arange(0, len(sphere.faces), 9), axis=0))
    assert not holed.is_watertight
    box = trimesh.creation.box(extents=[0.04, 0.04, 0.04])
    inverted = trimesh.creation.box(extents=[0.04, 0.04, 0.04])
    inverted.invert()
    for inner in (box, inverted):
        T, N = _soup(holed, inner)
        mask = buried_faces(T, N)
        assert not mask[:len(holed.faces)].any()
        assert mask[len(holed.faces):].all()
    T, N = _soup(inverted)
    assert not buried_faces(T, N).any()


def test_no_faces_and_lone_shell():
    assert buried_faces(np.zeros((0, 3, 3)), np.zeros((0, 3))).shape == (0,)
    T, N = _soup(trimesh.creation.icosphere(subdivisions=1, radius=0.05))
    assert not buried_faces(T, N).any()


# -- ground truth on pybullet_data's collision meshes -----------------------------------------

@pytest.fixture(scope="module", params=sorted(PYBULLET_ROBOTS))
def pybullet_robot(request):
    path = Path(pybullet_data.getDataPath()) / PYBULLET_ROBOTS[request.param]
    model = RobotModel.from_urdf(path, surface="collision")
    c = p.connect(p.DIRECT)
    body = p.loadURDF(str(path), useFixedBase=True, physicsClientId=c)
    info = [p.getJointInfo(body, i, physicsClientId=c)
            for i in range(p.getNumJoints(body, physicsClientId=c))]
    yield request.param, model, c, body, info
    p.disconnect(c)


def touchable_points(model: RobotModel, k: int, n: int, rng: np.random.Generator,
                     min_joints: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` random surface points of body ``k`` (faces of links moved by at least
    ``min_joints`` joints): (face (m,), p_B (m, 3)) whose points 0.1–3 mm outside have winding
    number ~0 with respect to every link of the body, i.e. really outside."""
    b = model.bodies[k]
    moved = np.array([model.chain.ancestors[model.chain.link_index(lk)].sum() >= min_joints
                      for lk in b.links])
    faces = np.flatnonzero(moved[b.face_link])
    f = rng.choice(faces, 10 * n, p=b.areas[faces] / b.areas[faces].sum())
    P = np.einsum("ij,ijk->ik", rng.dirichlet([1.0, 1.0, 1.0], len(f)), b.triangles[f])
    ok = np.ones(len(f), bool)
    for link in np.unique(b.face_link):
        T = b.triangles[b.face_link == link]
        for d in OFFSETS:
            ok[ok] = np.abs(winding(P[ok] + d * b.normals[f[ok]], T)) < 0.1
    return f[ok][:n], P[ok][:n]


def line_of_action_misses(model: RobotModel, c: int, body: int, info: list, n: int,
                          seed: int, hygiene: bool = True) -> tuple[int, list]:
    """Localize about ``n`` noise-free contacts at touchable points (:func:`touchable_points`)
    of the bodies holding links moved by ≥ 6 joints, shared by area (at least 20 each), with
    τ = J(p)ᵀ f, J from PyBullet (client ``c``, ``body``, joint ``info``). Returns the number
    of trials and the misses (link, face, distance of the answer from the line of action).
    ``hygiene`` is the localizer's option."""
    loc = Localizer(model, friction=0.5, noise_std=0.05, hygiene=hygiene)
    link_index = {i[12].decode(): i[0] for i in info}
    movable = [i[0] for i in info if i[2] != p.JOINT_FIXED]
    lo = np.where(np.isfinite(model.chain.lower), model.chain.lower, -np.pi)
    hi = np.where(np.isfinite(model.chain.upper), model.chain.upper, np.pi)
    rng = np.random.default_rng(seed)
    bodies = [k for k, b in enumerate(model.bodies)
              if max(model.chain.ancestors[model.chain.link_index(lk)].sum()
                     for lk in b.links) >= 6]
    area = np.array([model.bodies[k].areas.sum() for k in bodies])
    trials = []
    for k, a in zip(bodies, area):
        m = max(20, int(np.ceil(n * a / area.sum())))
        trials += [(k, f, p_B) for f, p_B in zip(*touchable_points(model, k, m, rng))]
    zeros = [0.0] * len(movable)
    misses = []
    for k, f, p_B in trials:
        b = model.bodies[k]
        nrm = b.normals[f]
        t1, t2 = tangent_basis(nrm[None])
        a, r = rng.uniform(0, 2 * np.pi), 0.4 * np.sqrt(rng.random())
        f_B = rng.uniform(5.0, 30.0) * (-nrm + r * (np.cos(a) * t1[0] + np.sin(a) * t2[0]))
        q = rng.uniform(lo, hi)
        X_WB, _ = model.body_poses(q)
        R_WB, p_WB = X_WB[k, :3, :3], X_WB[k, :3, 3]
        p_W, f_W = R_WB @ p_B + p_WB, R_WB @ f_B
        for j, qj in zip(movable, q):
            p.resetJointState(body, j, float(qj), physicsClientId=c)
        # calculateJacobian takes the point in the link frame
        link = b.links[b.face_link[f]]
        li = link_index[link]
        pos, orn = p.getLinkState(body, li, computeForwardKinematics=True,
                                  physicsClientId=c)[4:6]
        R = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        J, _ = p.calculateJacobian(body, li, (R.T @ (p_W - np.array(pos))).tolist(),
                                   q.tolist(), zeros, zeros, physicsClientId=c)
        est = loc.localize(q, np.array(J).T @ f_W)
        u = f_W / np.linalg.norm(f_W)
        off = est.best.point_world - p_W
        dist = np.linalg.norm(off - (off @ u) * u)
        if not (est.detected and dist < 1e-6):
            misses.append((link, int(f), float(dist)))
    return len(trials), misses


def test_noise_free_touchable_contacts_recovered_exactly(pybullet_robot):
    """≥ 200 noise-free contacts at touchable points of links moved by ≥ 6 joints: the answer
    lies on the true force's line of action within 1e-6 m in every trial."""
    name, model, c, body, info = pybullet_robot
    n, misses = line_of_action_misses(model, c, body, info, 240, seed=15)
    assert n >= 200, n
    assert not misses, f"{name}: {len(misses)} of {n} off the line of action: {misses[:10]}"


def test_prebuilt_masks_are_current():
    """The masks shipped for the shipped robots are what the current hygiene computes (a
    hygiene change must rewrite them: ``touchloc bench index --write-prebuilt``)."""
    from touchloc.localize import RobotModel
    from touchloc.localize.hierarchy import prebuilt_dir, surface_hash
    from touchloc.localize.hygiene import VERSION
    from touchloc.meshes import urdf_path

    model = RobotModel.from_urdf(urdf_path("panda"), surface="collision")
    for body in model.bodies:
        if not body.n_faces:
            continue
        path = prebuilt_dir() / f"buried-v{VERSION}-{surface_hash(body.triangles)}.npy"
        assert path.is_file(), f"no prebuilt mask for {body.name}"
        np.testing.assert_array_equal(np.load(path), buried_faces(body.triangles,
                                                                  body.normals))
