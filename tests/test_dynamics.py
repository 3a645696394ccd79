"""The compiled rigid-body dynamics computes what PyBullet computes: M(q) and h(q, q̇) against
calculateMassMatrix / calculateInverseDynamics on every shipped robot and pybullet_data's Panda
and KUKA iiwa, on a perturbed nominal body, and against the simulation itself after a payload."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet_data
import pytest

from touchloc.envs.arm import Arm
from touchloc.envs.dynamics import RigidBodyModel
from touchloc.envs.model_error import Friction, ModelErrorSpec, NominalModel, draw_model_error
from touchloc.envs.sim import Simulator
from touchloc.meshes import ROBOTS, FrictionSpec

DATA = Path(pybullet_data.getDataPath())
URDFS = {**{r: r for r in ROBOTS}, "pybullet_panda": str(DATA / "franka_panda" / "panda.urdf"),
         "kuka_iiwa": str(DATA / "kuka_iiwa" / "model.urdf")}
TOL = 1e-9  # N·m and kg·m², absolute


def _states(arm: Arm, rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    lo = np.where(arm.has_limits, arm.lower, -np.pi)
    hi = np.where(arm.has_limits, arm.upper, np.pi)
    return [(rng.uniform(lo, hi), rng.uniform(-2.0, 2.0, arm.dof)) for _ in range(n)]


@pytest.mark.parametrize("robot", list(URDFS))
def test_mass_matrix_and_bias_match_pybullet(robot):
    rng = np.random.default_rng(0)
    with Simulator() as sim:
        arm = Arm(sim, URDFS[robot])
        model = RigidBodyModel.from_body(sim.client, arm.id, arm.urdf, sim.gravity)
        assert model.n_dof == arm.dof
        for q, qd in _states(arm, rng, 20):
            M, h = model.dynamics(q, qd)
            np.testing.assert_allclose(M, arm.mass_matrix(q), rtol=0, atol=TOL)
            np.testing.assert_allclose(h, arm.bias_torque(q, qd), rtol=0, atol=TOL)
            np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12)


def test_the_arm_switch_and_a_tilted_base():
    """Arm(compiled_dynamics=True).dynamics() gives PyBullet's M and h; on a tilted base it
    takes gravity in the base frame and explains the simulated step (semi-implicit Euler:
    M (q̇⁺ − q̇) = dt (τ − h)), where PyBullet's calculateInverseDynamics, which ignores the
    base's orientation, does not."""
    rng = np.random.default_rng(1)
    with Simulator() as sim:
        exact = Arm(sim, "panda", name="a")
        fast = Arm(sim, "panda", name="b", base_position=(1.0, 0.0, 0.0),
                   compiled_dynamics=True)
        for q, qd in _states(exact, rng, 5):
            exact.reset(q, qd)
            fast.reset(q, qd)
            _, _, M0, h0 = exact.dynamics()
            q1, _, M1, h1 = fast.dynamics()
            np.testing.assert_array_equal(q1, q)
            np.testing.assert_allclose(M1, M0, rtol=0, atol=TOL)
            np.testing.assert_allclose(h1, h0, rtol=0, atol=TOL)
    tilt = np.array([0.2, -0.3, 0.1, 0.927])
    with Simulator() as sim:
        arm = Arm(sim, "panda", base_orientation=tuple(tilt / np.linalg.norm(tilt)),
                  compiled_dynamics=True)
        tau = np.zeros(arm.dof)
        arm.set_torque(tau)
        q, qd, M, h = arm.dynamics()
        M, h = M.copy(), h.copy()
        M_pb, h_pb = arm.mass_matrix(q), arm.bias_torque(q, qd)
        sim.step()
        assert np.abs(M @ (arm.qd - qd) - sim.timestep * (tau - h)).max() < 1e-8
        assert np.abs(M_pb @ (arm.qd - qd) - sim.timestep * (tau - h_pb)).max() > 1e-3


def test_perturbed_nominal_model_matches_pybullet():
    """The compiled nominal model takes each episode's perturbed inertials (PyBullet's own M
    and h of the perturbed body as the reference)."""
    rng = np.random.default_rng(2)
    with Simulator() as sim:
        arm = Arm(sim, "panda")
        states = _states(arm, rng, 5)
        exact = [arm.mass_matrix(q) for q, _ in states]
    spec = ModelErrorSpec(mass=0.2, com=0.02, inertia=0.3)
    nominal = NominalModel(arm.urdf, arm.link_names, Friction(FrictionSpec(), arm.dof),
                           compiled=True)
    try:
        for _ in range(3):
            nominal.load(draw_model_error(spec, len(arm.link_names), arm.dof, rng))
            for q, qd in states:
                M, h = nominal.dynamics(q, qd)
                Mp, hp = nominal.pybullet_dynamics(q, qd)
                np.testing.assert_allclose(M, Mp, rtol=0, atol=TOL)
                np.testing.assert_allclose(h, hp, rtol=0, atol=TOL)
            assert np.abs(nominal.dynamics(*states[0])[0] - exact[0]).max() > 1e-3  # perturbed
    finally:
        nominal.close()


def test_payload_follows_the_simulation():
    """After a payload is set, the compiled M and h explain the simulated step exactly
    (semi-implicit Euler: M (q̇⁺ − q̇) = dt (τ − h)), where PyBullet's calculateMassMatrix,
    whose tree was built before the payload, does not."""
    with Simulator() as sim:
        arm = Arm(sim, "panda", compiled_dynamics=True)
        q0 = arm.home
        arm.mass_matrix(q0)  # PyBullet builds its inverse-dynamics tree now
        arm.set_payload(2.0)
        tau = np.full(arm.dof, 1.0)
        arm.set_torque(tau)
        q, qd, M, h = arm.dynamics()
        M, h = M.copy(), h.copy()
        sim.step()
        step = M @ (arm.qd - qd) - sim.timestep * (tau - h)
        assert np.abs(step).max() < 1e-12
        stale = arm.mass_matrix(q) @ (arm.qd - qd) - sim.timestep * (tau - arm.bias_torque(q, qd))
        assert np.abs(stale).max() > 1e-4
