"""Residual policies: a learned correction on a scripted base (touchloc.training.residual)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402

import touchloc.envs  # noqa: E402, F401
from touchloc.training import config as cfgmod  # noqa: E402
from touchloc.training.baselines import make_baseline  # noqa: E402
from touchloc.training.residual import Residual, ResidualWrapper  # noqa: E402

ENV = "touchloc/PlanarArmRecovery-v0"
WRAPPER = "touchloc.training.residual.ResidualWrapper"


def test_zero_residual_replays_the_base_exactly():
    """With a zero residual the wrapped env is the baseline on the plain env, step for step."""
    plain, wrapped = gym.make(ENV), ResidualWrapper(gym.make(ENV), scale=0.5)
    base = make_baseline("retreat_localized", plain.unwrapped.robot_info)
    obs_p, info = plain.reset(seed=1000)
    base.reset(info)
    obs_w, _ = wrapped.reset(seed=1000)
    n = plain.unwrapped.robot_info.dof
    for _ in range(80):
        a = base.act(obs_p)
        np.testing.assert_array_equal(obs_w[:-n], obs_p)
        np.testing.assert_array_equal(obs_w[-n:], a)  # the base action is observed
        obs_p, r_p, term, trunc, _ = plain.step(a)
        obs_w, r_w, term_w, trunc_w, info_w = wrapped.step(np.zeros(n, np.float32))
        np.testing.assert_array_equal(info_w["action"], a)
        assert r_p == r_w and term == term_w and trunc == trunc_w
        if term or trunc:
            break
    assert wrapped.observation_space.contains(obs_w)


def test_residual_composition_is_scaled_and_clipped():
    env = gym.make(ENV)
    res = Residual(env.unwrapped.robot_info, scale=0.5)
    res.a_base = np.array([0.9, -0.2, 0.0], np.float32)
    np.testing.assert_allclose(res.action(np.array([1.0, 1.0, -3.0])), [1.0, 0.3, -0.5])
    with pytest.raises(ValueError, match="unknown residual base 'retreat_magic'"):
        Residual(env.unwrapped.robot_info, base="retreat_magic")
    with pytest.raises(ValueError, match="scale"):
        Residual(env.unwrapped.robot_info, scale=float("nan"))


def test_env_wrapper_config_errors_are_named(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"{ENV}:\n  env_wrapper: touchloc.training.residual.NoSuchWrapper\n")
    with pytest.raises(cfgmod.ConfigError, match="NoSuchWrapper.*cannot be imported"):
        cfgmod.load(bad, "ppo", ENV)
    both = tmp_path / "both.yaml"
    both.write_text(f"{ENV}:\n  env_wrapper: {WRAPPER}\nimitation:\n  teacher: retreat_oracle\n")
    with pytest.raises(cfgmod.ConfigError, match="imitation and env_wrapper"):
        cfgmod.load(both, "ppo", ENV)
    from touchloc.training.train import train

    # the shipped default PPO config is residual: cloning is pointed at the -bc config
    with pytest.raises(cfgmod.ConfigError, match="PlanarArmRecovery-v0-ppo-bc.yaml"):
        train(ENV, "ppo", imitation="retreat_oracle", out=tmp_path / "never")
    ok = tmp_path / "ok.yaml"
    ok.write_text(f"{ENV}:\n  env_wrapper:\n    - {WRAPPER}:\n        scale: 0.3\n")
    assert cfgmod.load(ok, "ppo", ENV).env_wrapper == [(WRAPPER, {"scale": 0.3})]


@pytest.fixture(scope="module")
def residual_run(tmp_path_factory):
    from touchloc.training.train import train

    out = tmp_path_factory.mktemp("residual")
    return train(
        ENV, "ppo", config=None, timesteps=256, seed=2, out=out, n_envs=1,
        overrides={"n_steps": 128, "batch_size": 64, "n_epochs": 1,
                   "env_wrapper": [{WRAPPER: {"base": "retreat_localized", "scale": 0.5}}],
                   "policy_kwargs": {"log_std_init": -1.0}},
        eval_freq=10_000, eval_episodes=1, checkpoint_freq=0, progress=False,
    )


def test_saved_residual_policy_acts_on_raw_observations_as_in_training(residual_run):
    """SB3Policy on the plain env reproduces the model acting in the training wrapper."""
    from touchloc.training.policy import SB3Policy

    policy = SB3Policy(residual_run)
    assert policy.config["env_wrapper"] == [{WRAPPER: {"base": "retreat_localized", "scale": 0.5}}]
    plain, wrapped = gym.make(ENV), ResidualWrapper(gym.make(ENV), scale=0.5)
    assert policy.obs_shape == plain.observation_space.shape  # what compare checks
    policy.bind(plain.unwrapped.robot_info)
    obs_p, info = plain.reset(seed=7)
    policy.reset(info)
    obs_w, _ = wrapped.reset(seed=7)
    for _ in range(40):
        a_p = policy.act(obs_p)
        r, _ = policy.model.predict(policy.normalize(obs_w), deterministic=True)
        obs_w, _, term, trunc, info_w = wrapped.step(r)
        np.testing.assert_array_equal(a_p, info_w["action"])
        obs_p, _, term_p, trunc_p, _ = plain.step(a_p)
        np.testing.assert_array_equal(obs_w[:len(obs_p)], obs_p)
        if term or trunc:
            break
    # without bind() it builds the robot from the env id it was trained on
    lazy = SB3Policy(residual_run)
    obs, info = plain.reset(seed=7)
    lazy.reset(info)
    assert lazy.act(obs).shape == (3,)
