"""Simulator facade, Arm input checking, obstacles and clearance."""

from __future__ import annotations

import numpy as np
import pytest
from test_sim_support import KUKA, arm_urdfs  # noqa: F401  (fixture)

from touchloc.envs import obstacles as ob
from touchloc.envs.arm import Arm
from touchloc.envs.sim import Simulator


def test_two_simulators_are_independent() -> None:
    with Simulator() as a, Simulator() as b:
        arm_a, arm_b = Arm(a, KUKA), Arm(b, KUKA)
        q0 = arm_a.home.copy()
        arm_a.set_torque(np.full(7, 5.0))  # no gravity compensation either: it will move
        a.step(200)
        assert np.linalg.norm(arm_a.q - q0) > 0.1
        np.testing.assert_array_equal(arm_b.q, q0)
        assert b.n_steps == 0 and a.n_steps == 200
        assert a.client.id != b.client.id


def test_close_is_idempotent() -> None:
    sim = Simulator()
    Arm(sim, KUKA)
    sim.close()
    sim.close()
    assert sim.closed
    with pytest.raises(RuntimeError, match="closed"):
        sim.step()


def test_timestep_is_1khz() -> None:
    with Simulator() as sim:
        assert sim.timestep == 1e-3
        assert sim.client.getPhysicsEngineParameters()["fixedTimeStep"] == 1e-3


def test_bodies_by_name() -> None:
    with Simulator() as sim:
        arm = Arm(sim, KUKA, name="iiwa")
        assert sim.body("iiwa") == arm.id
        with pytest.raises(KeyError, match="no body named 'nope'"):
            sim.body("nope")
        with pytest.raises(ValueError, match="already exists"):
            Arm(sim, KUKA, name="iiwa")


def test_unknown_urdf_path_is_a_clear_error(tmp_path) -> None:
    with Simulator() as sim, pytest.raises(FileNotFoundError, match="URDF not found"):
        Arm(sim, tmp_path / "missing.urdf")


def test_urdf_without_movable_joints_is_rejected(tmp_path) -> None:
    urdf = tmp_path / "block.urdf"
    urdf.write_text(
        '<robot name="block"><link name="base"><inertial><mass value="1"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link></robot>'
    )
    with Simulator() as sim, pytest.raises(ValueError, match="no movable joints"):
        Arm(sim, urdf)


def test_joint_count_mismatch_is_rejected() -> None:
    with Simulator() as sim:
        with pytest.raises(ValueError, match="7 movable joints.*expected 6"):
            Arm(sim, KUKA, expected_dof=6)
        arm = Arm(sim, KUKA, name="ok", expected_dof=7)
        with pytest.raises(ValueError, match=r"shape \(7,\).*got \(6,\)"):
            arm.set_torque(np.zeros(6))
        with pytest.raises(ValueError, match=r"shape \(7,\)"):
            arm.set_target(np.zeros(9))


def test_nan_and_inf_commands_are_rejected() -> None:
    with Simulator() as sim:
        arm = Arm(sim, KUKA)
        bad = np.zeros(7)
        bad[3] = np.nan
        with pytest.raises(ValueError, match=r"non-finite.*\[3\]"):
            arm.set_torque(bad)
        bad[3], bad[5] = 0.0, np.inf
        with pytest.raises(ValueError, match=r"non-finite.*\[5\]"):
            arm.set_target(bad)
        with pytest.raises(ValueError, match="numeric"):
            arm.set_torque(["a"] * 7)


def test_limits_are_enforced() -> None:
    with Simulator() as sim:
        arm = Arm(sim, KUKA)
        arm.set_torque(np.full(7, 1e6))
        sim.step()
        np.testing.assert_allclose(arm.tau_cmd, arm.effort_limit)
        # A target outside the joint range is tracked to just inside it.
        arm.reset(arm.home)
        target = arm.home.copy()
        target[1] = arm.upper[1] + 1.0
        arm.set_target(target)
        peak = 0.0
        for _ in range(1500):
            sim.step()
            peak = max(peak, float(np.max(np.abs(arm.qd) / arm.velocity_limit)))
        assert arm.q[1] < arm.upper[1]
        assert arm.q[1] == pytest.approx(arm.upper[1] - 0.02, abs=1e-3)
        assert peak <= 1.0 + 1e-9


def test_computed_torque_tracks_on_light_links(arm_urdfs) -> None:  # noqa: F811
    # Joint-space PD goes unstable on the Panda's light distal links; computed torque must not.
    with Simulator() as sim:
        arm = Arm(sim, arm_urdfs["panda"])
        q0 = arm.home.copy()
        target = q0 + 0.3
        arm.set_target(target)
        sim.step(1000)
        np.testing.assert_allclose(arm.q, target, atol=1e-4)
        assert np.max(np.abs(arm.qd)) < 1e-3


def test_obstacle_overlapping_the_arm_is_rejected() -> None:
    with Simulator() as sim:
        arm = Arm(sim, KUKA)
        p_WL, _ = arm.link_frames()
        with pytest.raises(ValueError, match="overlaps link"):
            ob.spawn(sim, ob.Box((0.05, 0.05, 0.05)), p_WL[3], arms=arm)
        # A small sphere deep inside a link: no triangle crosses, still an overlap.
        with pytest.raises(ValueError, match="overlaps link"):
            ob.spawn(sim, ob.Sphere(0.005), p_WL[3] + [0.0, 0.0, 0.05], arms=arm)
        with pytest.raises(ValueError, match="less than the"):
            cl = ob.clearance(arm, ob.Sphere(0.05), p_WL[3] + [0.3, 0.0, 0.0])
            ob.spawn(
                sim,
                ob.Sphere(0.05),
                p_WL[3] + [0.3, 0, 0],
                arms=arm,
                min_clearance=cl.distance + 0.01,
            )
        assert sim.bodies.keys() == {"arm"}  # nothing spawned by the failures


def test_unknown_mesh_path_is_a_clear_error(tmp_path) -> None:
    with Simulator() as sim, pytest.raises(FileNotFoundError, match="mesh file not found"):
        ob.spawn(sim, ob.Mesh(tmp_path / "nope.obj"), [1.0, 0.0, 0.0])


def test_fcl_clearance_matches_pybullet_closest_points() -> None:
    # Independent check: PyBullet's own closest-point query (GJK on the same hulls), which
    # reports ~1 mm less because of its collision margin.
    rng = np.random.default_rng(7)
    shapes = [ob.Sphere(0.05), ob.Box((0.05, 0.03, 0.04)), ob.Cylinder(0.03, 0.1)]
    with Simulator() as sim:
        arm = Arm(sim, KUKA)
        arm.reset(arm.home + rng.uniform(-0.5, 0.5, 7))
        diffs = []
        for i in range(12):
            shape = shapes[i % 3]
            p_WO = rng.uniform([-0.6, -0.6, 0.0], [0.6, 0.6, 1.2])
            cl = ob.clearance(arm, shape, p_WO)
            if cl.overlapping or cl.distance < 0.01:
                continue
            o = ob.spawn(sim, shape, p_WO, arms=arm)
            d_pb = min(c[8] for c in sim.client.getClosestPoints(arm.id, o.id, 2.0))
            diffs.append(cl.distance - d_pb)
            # nearest points are in world and really are cl.distance apart
            assert np.linalg.norm(cl.p_WA - cl.p_WO) == pytest.approx(cl.distance, abs=1e-6)
            sim.remove_body(o.name)
        assert len(diffs) >= 6
        assert np.all(np.abs(np.array(diffs) - 0.001) < 0.0015)


def test_mesh_obstacle_and_mass(tmp_path) -> None:
    import trimesh

    path = tmp_path / "tet.obj"
    trimesh.creation.icosphere(subdivisions=1, radius=0.05).export(path)
    with Simulator() as sim:
        arm = Arm(sim, KUKA)
        fixed = ob.spawn(sim, ob.Mesh(path), [0.6, 0.0, 0.3], arms=arm)
        free = ob.spawn(sim, ob.Mesh(path), [0.6, 0.3, 0.3], mass=0.5, arms=arm)
        sim.step(100)
        c = sim.client
        assert c.getBasePositionAndOrientation(fixed.id)[0] == pytest.approx((0.6, 0.0, 0.3))
        assert c.getBasePositionAndOrientation(free.id)[0][2] < 0.29  # falls under gravity
        assert c.getDynamicsInfo(free.id, -1)[0] == pytest.approx(0.5)
