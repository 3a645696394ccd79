"""The retreat task (``touchloc/<Robot>Retreat-v1``), Gymnasium-Robotics style: every test
over ``RETREAT_IDS`` where it is cheap, on one arm where it is not. Success is judged against
python-fcl's clearance and PyBullet's contacts, not against the env's own bookkeeping."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from touchloc.envs import GENERIC_RETREAT_ID, RETREAT_IDS, V1_IDS, retreat_id
from touchloc.envs.recovery import RecoveryEnv
from touchloc.meshes.benchmark import benchmark_rules
from touchloc.training.baselines import make_baseline

RULES = benchmark_rules().retreat
PANDA = "touchloc/PandaRetreat-v1"


def test_one_retreat_id_per_recovery_id():
    assert sorted(RETREAT_IDS) == sorted(retreat_id(i.removesuffix("-v1")) for i in V1_IDS)
    assert "touchloc/PandaRetreat-v1" in RETREAT_IDS


@pytest.mark.parametrize("env_id", RETREAT_IDS)
def test_checker_horizon_and_the_recovery_observation(env_id):
    env = gym.make(env_id)
    try:
        assert env.spec.max_episode_steps == RULES.max_episode_steps
        u = env.unwrapped
        rec = gym.make(env_id.replace("Retreat", "Recovery"))
        try:
            # the same observation: a recovery policy or baseline reads a retreat env
            assert u.observation_space == rec.unwrapped.observation_space
            assert u.layout == rec.unwrapped.layout
        finally:
            rec.close()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            check_env(u, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", RETREAT_IDS)
def test_starts_at_a_detection_the_arm_survived(env_id):
    env = gym.make(env_id, localization="none")
    u = env.unwrapped
    try:
        for seed in range(3):
            _, info = env.reset(seed=seed)
            assert info["detected"] and u.episode.damage == ""
            assert info["impact_peak_force"] > 0.0
            # the clearance is the detection's (fcl, now), not the start pose's
            assert info["clearance"] == pytest.approx(u._clearance())
            assert info["clearance"] < RULES.clearance
    finally:
        env.close()


def _run(env, policy, seed):
    """One episode: (rewards, infos, terminated)."""
    obs, info = env.reset(seed=seed)
    policy.reset(info)
    rewards, infos = [], []
    while True:
        obs, r, terminated, truncated, info = env.step(policy.act(obs))
        rewards.append(r)
        infos.append(info)
        if terminated or truncated:
            return rewards, infos, terminated


def test_the_torque_retreat_clears_and_holding_still_does_not():
    env = gym.make(PANDA, localization="none")
    u = env.unwrapped
    try:
        wins = 0
        reflex = make_baseline("reflex_retreat", u.robot_info)
        for seed in range(5):
            _, infos, terminated = _run(env, reflex, seed)
            last = infos[-1]
            if last["is_success"]:
                wins += 1
                assert terminated and not last["in_contact"] and last["recontacts"] == 0
                assert last["clearance"] >= RULES.clearance
                assert not [c for c in u.sim.contact_points(u.obstacle.id)
                            if u.arm.id in (c.body_a, c.body_b)]
            assert all(not i["is_success"] for i in infos[:-1])
        assert wins >= 3
        stop = make_baseline("stop", u.robot_info)
        for seed in range(5):
            _, infos, _ = _run(env, stop, seed)
            assert not infos[-1]["is_success"]
            assert max(i["clearance"] for i in infos) < RULES.clearance
    finally:
        env.close()


def test_the_reward_is_the_same_under_every_localization():
    envs = {m: gym.make(PANDA, localization=m) for m in ("none", "oracle", "estimate")}
    try:
        reflex = make_baseline("reflex_retreat", envs["none"].unwrapped.robot_info)
        obs, info = envs["none"].reset(seed=7)
        reflex.reset(info)
        actions, rewards = [], []
        while True:
            a = reflex.act(obs)
            obs, r, te, tr, _ = envs["none"].step(a)
            actions.append(a)
            rewards.append(r)
            if te or tr:
                break
        for mode in ("oracle", "estimate"):
            envs[mode].reset(seed=7)
            got = [envs[mode].step(a)[1] for a in actions]
            assert got == pytest.approx(rewards, abs=1e-9), mode
    finally:
        for e in envs.values():
            e.close()


def test_outcome_rules():
    env = gym.make(PANDA, localization="none")
    try:
        u = env.unwrapped
        env.reset(seed=0)
        sc, q, c = u.episode.scenario, u.arm.q, RULES.clearance
        judge = u.task.outcome
        ok = judge(sc, q, 0.0, False, 0.0, c - 0.01, c, 0.0, False, damage="")
        assert ok.success and ok.terminated and ok.terms["success"] > 0
        assert ok.terms["clearance"] == pytest.approx(20.0 * 0.01)
        # the clearance counts up to the task's, no further
        far = judge(sc, q, 0.0, False, 0.0, c, c + 0.5, 0.0, False, damage="")
        assert far.terms["clearance"] == 0.0
        touching = judge(sc, q, 10.0, True, 0.0, c - 0.01, c, 0.0, False, damage="")
        assert not touching.success and not touching.terminated
        again = judge(sc, q, 10.0, False, 0.0, 0.0, c, 0.0, True, damage="")
        assert not again.success and again.terminated and again.terms["recontact"] < 0
        hurt = judge(sc, q, 500.0, False, 0.0, 0.0, c, 0.0, False, damage="contact force")
        assert not hurt.success and hurt.terminated and hurt.terms["damage"] < 0
        # no estimate-dependent term: the retreat speed is ignored
        assert judge(sc, q, 0.0, True, 0.0, 0.0, 0.0, 0.3, False, damage="").reward == \
            judge(sc, q, 0.0, True, 0.0, 0.0, 0.0, -0.3, False, damage="").reward
    finally:
        env.close()


def test_generic_id_and_bad_input():
    env = gym.make(GENERIC_RETREAT_ID, robot="planar")
    try:
        env.reset(seed=0)
        for _ in range(RULES.max_episode_steps):
            *_, te, tr, _ = env.step(np.zeros(env.action_space.shape, np.float32))
            if te or tr:
                break
        assert te or tr
    finally:
        env.close()
    with pytest.raises(ValueError, match="task must be one of"):
        RecoveryEnv(robot="planar", task="escape")
    with pytest.raises(ValueError, match="v1 task"):
        RecoveryEnv(robot="planar", task="retreat", version=0)


def test_reflex_retreat_reads_no_contact_fields():
    env = gym.make(PANDA)
    try:
        u = env.unwrapped
        lay = u.layout
        a, b = (make_baseline("reflex_retreat", u.robot_info) for _ in range(2))
        obs, info = env.reset(seed=3)
        a.reset(info)
        b.reset(info)
        for _ in range(10):
            blind = obs.copy()
            for k in ("link", "p_W", "n_W", "force", "confidence", "goal"):
                blind[lay[k]] = 0.0
            act = a.act(obs)
            np.testing.assert_array_equal(act, b.act(blind))
            obs, _, te, tr, _ = env.step(act)
            if te or tr:
                break
    finally:
        env.close()
