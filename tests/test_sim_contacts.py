"""Exact contact torques against the dynamics residual; the momentum observer against both."""

from __future__ import annotations

import numpy as np
import pytest
from test_sim_support import arm_urdfs, contact_scenario  # noqa: F401  (fixture)

from touchloc.envs.arm import Arm
from touchloc.envs.contacts import (
    contact_torque,
    contacts,
    dynamics_residual,
    net_force,
    summary,
)
from touchloc.envs.observer import ExactEstimator, MomentumObserver
from touchloc.envs.scenarios import drive_into
from touchloc.envs.sim import Simulator

APPROACH, HOLD = 0.5, 0.4  # s


@pytest.mark.parametrize("robot", ["panda", "kuka"])
def test_collisions_on_links_3_to_7(robot, arm_urdfs) -> None:  # noqa: F811
    with Simulator() as sim:
        arm = Arm(sim, arm_urdfs[robot])
        for link in range(2, 7):  # links 3..7 (index 0 is link 1)
            _check_one_collision(sim, arm, link)


def _check_one_collision(sim: Simulator, arm: Arm, link: int) -> None:
    q0, q1, obstacle = contact_scenario(arm, link)
    observer = MomentumObserver(arm)
    exact = ExactEstimator(arm)
    filtered = np.zeros(arm.dof)  # the first-order filter the observer should equal
    alpha = observer.gain * sim.timestep
    rel_residual, rel_observer, filter_err = [], [], []
    touched: set[str] = set()
    hold_start = round(APPROACH / sim.timestep)
    settle = round(5.0 / observer.gain / sim.timestep)
    n_steps = round((APPROACH + HOLD) / sim.timestep)
    scale = 0.0
    for k in drive_into(arm, q0, q1, APPROACH, HOLD):
        pts = contacts(arm)
        tau = contact_torque(arm, pts)
        assert np.allclose(tau, exact.update())
        r = observer.update()
        filtered += alpha * (tau - filtered)
        filter_err.append(np.max(np.abs(r - filtered)))
        scale = max(scale, np.max(np.abs(tau)))
        if not pts:
            assert k < hold_start, "contact lost during the hold"
            continue
        touched |= {p.link for p in pts}
        # the env's contact force and true contact: the same points, summed and averaged
        f = net_force(arm)
        np.testing.assert_allclose(f, np.sum([pt.f_W for pt in pts], axis=0), atol=1e-9)
        tc = summary(pts)
        assert tc["force"] == pytest.approx(np.linalg.norm(f), rel=1e-9)
        assert tc["link"] in {pt.link for pt in pts}
        assert np.linalg.norm(tc["n_W"]) == pytest.approx(1.0)
        for pt in pts:  # the arm's side: outward normal towards the sphere, force pushing in
            to_centre = obstacle.p_WO - pt.p_WC
            assert pt.normal_W @ to_centre == pytest.approx(np.linalg.norm(to_centre), rel=0.05)
            assert pt.f_W @ pt.normal_W < 0.0
        res = dynamics_residual(arm)
        rel_residual.append(np.linalg.norm(tau - res) / np.linalg.norm(res))
        if k >= n_steps - settle:  # the press has settled; the observer had 5/K_O since
            rel_observer.append(np.linalg.norm(r - tau) / np.linalg.norm(tau))
    sim.remove_body(obstacle.name)
    name = arm.link_name(link)
    assert name in touched, f"{name} never touched (touched {touched})"
    assert len(rel_residual) > 0.4 * HOLD / sim.timestep
    assert np.median(rel_residual) <= 1e-6, (name, np.median(rel_residual))
    assert len(rel_observer) == settle
    # PyBullet's per-step contact force chatters by ~1 % (manifold points come and go)
    # even in a static press; the observer averages it, so compare typical steps.
    assert np.median(rel_observer) <= 0.02, (name, np.median(rel_observer))
    assert max(rel_observer) <= 0.05, (name, max(rel_observer))
    # Stronger: the discrete observer *is* the first-order filter of the exact torque.
    assert max(filter_err) <= 1e-6 * scale


def test_residual_is_zero_in_free_motion(arm_urdfs) -> None:  # noqa: F811
    # Guards the sign/frame conventions above: without contacts both sides vanish.
    with Simulator() as sim:
        arm = Arm(sim, arm_urdfs["panda"])
        q0 = arm.home.copy()
        observer = MomentumObserver(arm)
        for k in drive_into(arm, q0, q0 + 0.5, 0.3, 0.0):
            assert not contacts(arm)
            tau_scale = np.max(np.abs(arm.tau_cmd))
            assert np.max(np.abs(dynamics_residual(arm))) < 1e-9 * max(tau_scale, 1.0), k
            assert np.max(np.abs(observer.update())) < 1e-9
