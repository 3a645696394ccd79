"""RecoveryTask judges a control step: damage by force or joint limit, success at the goal
out of contact, the episode's end, and the reward as the sum of its terms."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import touchloc.envs  # noqa: F401
from touchloc.envs.reward import TERMS
from touchloc.envs.task import GOAL_TOL


@pytest.fixture(scope="module")
def panda():
    env = gym.make("touchloc/PandaRecovery-v0", localization="none")
    env.reset(seed=0, options={"start": "motion"})
    yield env.unwrapped
    env.close()


def _outcome(u, q, force=0.0, in_contact=False, d_before=1.0):
    return u.task.outcome(u.scenario, np.asarray(q, float), force, in_contact, d_before,
                          0.05, 0.05, 0.0, False)


def test_force_above_the_limit_is_damage_and_ends_the_episode(panda):
    u = panda
    q = u.scenario.q_start
    limit = u.task.config.force_limit
    below = _outcome(u, q, force=0.99 * limit, in_contact=True)
    assert below.damage == "" and not below.terminated
    above = _outcome(u, q, force=1.01 * limit, in_contact=True)
    assert above.damage.startswith("contact force") and above.terminated
    assert not above.success
    assert above.terms["damage"] == -u.task.weights.damage
    assert above.reward == pytest.approx(sum(above.terms.values()))
    assert set(above.terms) == set(TERMS)


def test_a_joint_at_its_limit_is_damage(panda):
    u = panda
    q = np.array(u.scenario.q_start, float)
    j = int(np.flatnonzero(u.arm.has_limits)[0])
    q[j] = u.arm.upper[j]
    out = _outcome(u, q)
    assert out.damage == f"joint limit at joints [{j}]" and out.terminated


def test_success_needs_the_goal_and_no_contact(panda):
    u = panda
    g = np.array(u.scenario.q_goal, float)
    near = g + 0.9 * GOAL_TOL
    ok = _outcome(u, near, d_before=0.5)
    assert ok.success and ok.terminated and ok.terms["success"] == u.task.weights.success
    # progress: the decrease of the distance to the goal, out of contact only
    assert ok.terms["progress"] == pytest.approx(
        u.task.weights.progress * (0.5 - np.linalg.norm(near - g)))
    touching = _outcome(u, near, in_contact=True, d_before=0.5)
    assert not touching.success and not touching.terminated
    assert touching.terms["progress"] == 0.0
    far = _outcome(u, g + 1.1 * GOAL_TOL)
    assert not far.success and not far.terminated
