"""Forward kinematics and the wrench-to-torque map against PyBullet's own Jacobians."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
import pytest

from touchloc.localize.kinematics import forward_kinematics, point_jacobian, wrench_to_torque
from touchloc.localize.urdf import load_urdf
from touchloc.meshes import urdf_path

ROBOTS = {
    "planar": lambda: urdf_path("planar"),
    "panda": lambda: urdf_path("panda"),
    "curved": lambda: urdf_path("curved"),
    "pybullet_data_panda": lambda: Path(pybullet_data.getDataPath()) / "franka_panda/panda.urdf",
    "kuka": lambda: Path(pybullet_data.getDataPath()) / "kuka_iiwa/model.urdf",
}


@pytest.fixture(params=sorted(ROBOTS))
def robot(request):
    path = ROBOTS[request.param]()
    _, chain = load_urdf(path)
    c = p.connect(p.DIRECT)
    body = p.loadURDF(str(path), useFixedBase=True, physicsClientId=c)
    count = p.getNumJoints(body, physicsClientId=c)
    info = [p.getJointInfo(body, i, physicsClientId=c) for i in range(count)]
    by_name = {i[12].decode(): i[0] for i in info}
    movable = [i[0] for i in info if i[2] != p.JOINT_FIXED]
    assert [info[i][1].decode() for i in movable] == list(chain.joint_names)
    yield chain, c, body, by_name, movable
    p.disconnect(c)


def _set(c, body, movable, q):
    for k, j in enumerate(movable):
        p.resetJointState(body, j, float(q[k]), physicsClientId=c)


def _random_q(chain, rng):
    lo = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)
    hi = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
    return rng.uniform(lo, hi)


def test_point_jacobian_matches_pybullet(robot):
    chain, c, body, by_name, movable = robot
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = _random_q(chain, rng)
        _set(c, body, movable, q)
        X = forward_kinematics(chain, q)
        for li, name in enumerate(chain.link_names):
            if name not in by_name or not chain.ancestors[li].any():
                continue
            p_L = rng.normal(size=3) * 0.1
            zeros = [0.0] * len(q)
            J_pb, _ = p.calculateJacobian(body, by_name[name], p_L.tolist(), q.tolist(), zeros,
                                          zeros, physicsClientId=c)
            p_W = X[li, :3, :3] @ p_L + X[li, :3, 3]
            np.testing.assert_allclose(point_jacobian(chain, X, li, p_W), np.array(J_pb),
                                       atol=1e-9, err_msg=name)


def test_wrench_map_gives_jacobian_transpose_force(robot):
    """tau = A_L (f_L, p_L x f_L) equals J_p^T f_W with PyBullet's J_p, for every link."""
    chain, c, body, by_name, movable = robot
    rng = np.random.default_rng(2)
    q = _random_q(chain, rng)
    _set(c, body, movable, q)
    X = forward_kinematics(chain, q)
    A = wrench_to_torque(chain, X)
    for li, name in enumerate(chain.link_names):
        if name not in by_name:
            continue
        p_L, f_W = rng.normal(size=3) * 0.1, rng.normal(size=3) * 10
        zeros = [0.0] * len(q)
        J_pb, _ = p.calculateJacobian(body, by_name[name], p_L.tolist(), q.tolist(), zeros, zeros,
                                      physicsClientId=c)
        f_L = X[li, :3, :3].T @ f_W
        tau = A[li] @ np.concatenate([f_L, np.cross(p_L, f_L)])
        np.testing.assert_allclose(tau, np.array(J_pb).T @ f_W, atol=1e-9, err_msg=name)


def test_link_poses_match_pybullet(robot):
    # PyBullet reports link states in single precision (1e-8 errors even with zero inertial
    # offsets, while its Jacobians agree with ours to 1e-16), hence the looser tolerance here.
    chain, c, body, by_name, movable = robot
    rng = np.random.default_rng(3)
    q = _random_q(chain, rng)
    _set(c, body, movable, q)
    X = forward_kinematics(chain, q)
    for li, name in enumerate(chain.link_names):
        if name not in by_name:
            continue
        s = p.getLinkState(body, by_name[name], computeForwardKinematics=True, physicsClientId=c)
        np.testing.assert_allclose(X[li, :3, 3], s[4], atol=1e-6, err_msg=name)
        R = np.array(p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        np.testing.assert_allclose(X[li, :3, :3], R, atol=1e-6, err_msg=name)


def test_batched_kinematics_equal_single():
    _, chain = load_urdf(urdf_path("panda"))
    rng = np.random.default_rng(4)
    Q = np.stack([_random_q(chain, rng) for _ in range(6)])
    XB = forward_kinematics(chain, Q)
    AB = wrench_to_torque(chain, XB)
    for b in range(len(Q)):
        X = forward_kinematics(chain, Q[b])
        np.testing.assert_allclose(XB[b], X, atol=1e-14)
        np.testing.assert_allclose(AB[b], wrench_to_torque(chain, X), atol=1e-14)


def test_prismatic_joint_moves_along_axis(tmp_path):
    urdf = tmp_path / "slider.urdf"
    urdf.write_text(
        """<robot name="s"><link name="base"/><link name="cart"/>
        <joint name="slide" type="prismatic"><parent link="base"/><child link="cart"/>
        <origin xyz="0.1 0 0"/><axis xyz="0 1 0"/>
        <limit lower="-1" upper="1" effort="10" velocity="1"/></joint></robot>"""
    )
    _, chain = load_urdf(urdf)
    X = forward_kinematics(chain, np.array([0.3]))
    np.testing.assert_allclose(X[1, :3, 3], [0.1, 0.3, 0.0])
    A = wrench_to_torque(chain, X)
    # a force along the axis is felt fully, a moment not at all
    np.testing.assert_allclose(A[1, 0], [0, 1, 0, 0, 0, 0])
