"""Edge features: the normal fans of sharp convex edges, and the contacts only they fit."""

from __future__ import annotations

import numpy as np
import trimesh

from touchloc.envs.recovery import robot_model
from touchloc.localize import Localizer
from touchloc.localize.surface import edge_faces, face_normals
from touchloc.meshes import urdf_path


def test_cube_edges_get_fans_in_supporting_planes():
    box = trimesh.creation.box((0.2, 0.1, 0.05))
    T = np.asarray(box.vertices)[np.asarray(box.faces)]
    N = face_normals(T)
    S, M, src = edge_faces(T, N, step=np.radians(20.0))
    # 12 edges of 90°, four normals strictly inside each fan (18° apart), two triangles each
    assert S.shape == (12 * 4 * 2, 3, 3) and M.shape == (96, 3) and len(src) == 96
    assert np.allclose(np.linalg.norm(M, axis=1), 1.0)
    assert np.allclose(face_normals(S), M, atol=1e-9)  # wound outward
    V = np.asarray(box.vertices)
    for tri, n in zip(S, M):
        e = tri[1] - tri[0]
        # on the edge, in a supporting plane: every vertex of the box lies on its inner side
        assert np.all((V - tri[0]) @ n <= 1e-12)
        # strictly between two face normals: inside the edge's fan, off the faces
        dots = N @ n
        assert np.sum(dots > 0.25) == 4 and np.max(dots) < 0.99  # (two faces × 2 triangles)
        assert abs(e @ n) < 1e-9 or abs((tri[2] - tri[0]) @ n) < 1e-9
    # inside out, every edge is concave: no fans
    assert len(edge_faces(T[:, ::-1], -N)[0]) == 0


def test_square_on_corner_contact_fits_only_with_edges():
    """A planar link's tip corner pushed along the middle of its normal fan (outside both
    faces' friction cones): without edge features nothing fits; with them the corner does."""
    plain = robot_model(urdf_path("planar"), "collision", in_plane=True)
    edged = robot_model(urdf_path("planar"), "collision", in_plane=True, edges=True)
    q = np.array([0.3, 0.5, -0.4])
    k = plain.body_index("link3")
    X_WB, _ = plain.body_poses(q)
    R, t = X_WB[k, :3, :3], X_WB[k, :3, 3]
    p_B = np.array([1.0, 0.1, 0.0])  # tip corner of the wedge link (x = 1, y = +0.1)
    n_B = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    p_W, f_W = R @ p_B + t, -20.0 * (R @ n_B)
    tau = plain.torque(q, "link3", p_W, f_W)
    est_plain = Localizer(plain, noise_std=0.05).localize(q, tau, force=True)
    est_edged = Localizer(edged, noise_std=0.05).localize(q, tau, force=True)
    assert est_plain.best.residual > 100.0
    assert est_edged.best.residual < 1e-6
    assert est_edged.best.link == "link3"
    assert np.linalg.norm((est_edged.best.point_world - p_W)[:2]) < 2e-3
