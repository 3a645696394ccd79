"""Training machinery: a short run end to end, save/load round trip, config errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from touchloc.training import config as cfgmod  # noqa: E402
from touchloc.training.policy import SB3Policy  # noqa: E402
from touchloc.training.train import train  # noqa: E402

STAND_IN = "Pendulum-v1"  # a tiny continuous-control env: tests the machinery, not the task


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    return train(
        STAND_IN,
        "ppo",
        config=None,
        timesteps=2048,
        seed=3,
        out=out,
        n_envs=2,  # exercises SubprocVecEnv and the eval-frequency division
        overrides={"n_steps": 256, "batch_size": 128, "n_epochs": 2},
        eval_freq=1024,
        eval_episodes=2,
        checkpoint_freq=1024,
        progress=False,
    )


def test_run_directory_holds_everything(run_dir):
    for name in ("model.zip", "vecnormalize.pkl", "config.yaml", "metrics.json"):
        assert (run_dir / name).is_file(), name
    assert (run_dir / "learning_curve.png").stat().st_size > 1000
    assert list((run_dir / "checkpoints").glob("*.zip"))
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["seed"] == 3 and metrics["timesteps"] >= 2048
    # eval every 1024 env steps with 2 envs -> evaluations at 1024 and 2048
    assert metrics["eval_timesteps"] == [1024, 2048]
    cfg = cfgmod.load(run_dir / "config.yaml", "ppo", STAND_IN)  # resolved config re-reads
    assert cfg.hyperparams["n_steps"] == 256 and cfg.n_envs == 2


def test_save_load_round_trip_gives_identical_actions(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([lambda: gym.make(STAND_IN)]))
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    model.save(tmp_path / "model.zip")
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    loaded = SB3Policy(tmp_path)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(20, 3)).astype(np.float32) * [1, 1, 8]
    for o in obs:
        want, _ = model.predict(venv.normalize_obs(o[None]), deterministic=True)
        np.testing.assert_array_equal(loaded.act(o), want[0])
    assert loaded.obs_rms is not None


def test_policy_on_plain_env_is_deterministic(run_dir):
    import gymnasium as gym

    policy = SB3Policy(run_dir)
    assert policy.env_id == STAND_IN

    def rollout() -> list[float]:
        env = gym.make(STAND_IN)
        obs, _ = env.reset(seed=7)
        policy.reset()
        total = []
        for _ in range(50):
            obs, r, *_ = env.step(policy.act(obs))
            total.append(float(r))
        return total

    assert rollout() == rollout()


def test_bad_config_key_is_named(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("touchloc/X-v0:\n  n_envs: 1\n  learning_rat: 3.0e-4\n")
    with pytest.raises(cfgmod.ConfigError, match="learning_rat"):
        cfgmod.load(path, "ppo", "touchloc/X-v0")
    with pytest.raises(cfgmod.ConfigError, match="train_freq"):  # a SAC key is not a PPO key
        cfgmod.resolve({"train_freq": 1}, "ppo")


def test_unknown_algo_is_named():
    with pytest.raises(cfgmod.ConfigError, match="'a2cx'.*ppo, sac"):
        cfgmod.load(None, "a2cx")


def test_cli_reports_config_errors(tmp_path, capsys):
    from touchloc.cli import main

    path = tmp_path / "bad.yaml"
    path.write_text("n_envs: 1\nbogus_key: 1\n")
    assert main(["train", "--env", STAND_IN, "--config", str(path), "--out", str(tmp_path)]) == 2
    assert "bogus_key" in capsys.readouterr().err
    assert main(["train", "--env", STAND_IN, "--algo", "dqnx", "--out", str(tmp_path)]) == 2
    assert "dqnx" in capsys.readouterr().err


def test_zoo_style_values_resolve():
    cfg = cfgmod.resolve(
        {
            "policy_kwargs": "dict(net_arch=[32, 32], activation_fn=nn.Tanh)",
            "normalize": "dict(norm_obs=True, norm_reward=False)",
            "learning_rate": "lin_3e-4",
        },
        "ppo",
    )
    kw = cfgmod.algo_kwargs(cfg)
    assert kw["policy_kwargs"]["net_arch"] == [32, 32]
    assert kw["policy_kwargs"]["activation_fn"].__name__ == "Tanh"
    assert kw["learning_rate"](0.5) == pytest.approx(1.5e-4)
    assert cfg.normalize == {"norm_obs": True, "norm_reward": False}


def test_shipped_configs_are_valid():
    from pathlib import Path

    import touchloc.training

    root = Path(touchloc.training.__file__).parent / "configs"
    import re

    for path in sorted(root.glob("*.yaml")):
        # <Env>-<algo>[-<variant>].yaml
        env, algo = re.fullmatch(r"(.+-v\d+)-(ppo|sac)(?:-[a-z]+)?", path.stem).groups()
        cfg = cfgmod.load(path, algo, f"touchloc/{env}")
        cfgmod.algo_kwargs(cfg)
        # None: one env per core; a fixed count must fit the shared 2-core machine
        assert cfg.n_envs is None or cfg.n_envs <= 2


def _planar_train(out):
    return train(
        "touchloc/PlanarArmRecovery-v0", "ppo", timesteps=256, seed=1, out=out, n_envs=1,
        localization="oracle", overrides={"n_steps": 128, "batch_size": 64, "n_epochs": 1},
        eval_freq=10_000, eval_episodes=1, checkpoint_freq=0, progress=False,
        imitation=False,  # the shipped config's imitation section takes minutes
    )


@pytest.fixture(scope="module")
def planar_runs(tmp_path_factory):
    """Two runs of the same short training on the real planar env, same seed."""
    envs = pytest.importorskip("touchloc.envs")
    env_id = "touchloc/PlanarArmRecovery-v0"
    if env_id not in getattr(envs, "ENV_IDS", ()):
        pytest.skip("recovery envs not registered")
    return env_id, [_planar_train(tmp_path_factory.mktemp(f"planar{i}")) for i in range(2)]


def test_real_env_train_then_evaluate_is_reproducible(planar_runs):
    """Same seed, same training: identical network parameters and normalization statistics,
    so identical actions and identical per-episode outcomes when evaluated on the same seeds."""
    import torch

    evaluate = pytest.importorskip("touchloc.training.evaluate").evaluate
    env_id, (run_a, run_b) = planar_runs
    a, b = SB3Policy(run_a), SB3Policy(run_b)
    assert a.env_kwargs == {"localization": "oracle"}
    sa, sb = a.model.policy.state_dict(), b.model.policy.state_dict()
    assert list(sa) == list(sb)
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    np.testing.assert_array_equal(a.obs_rms.mean, b.obs_rms.mean)
    np.testing.assert_array_equal(a.obs_rms.var, b.obs_rms.var)
    assert json.loads((run_a / "metrics.json").read_text())["timesteps"] >= 256
    first = evaluate(env_id, a, 2, seed=11, progress=False, localization="oracle")
    again = evaluate(env_id, b, 2, seed=11, progress=False, localization="oracle")
    for d in (first, again):
        d.pop("wall_s", None)
    assert first == again  # outcomes, forces, times, steps: every per-episode figure
    assert first["episodes"] == 2 and len(first["outcomes"]) == 2
    assert first["outcomes"].count("success") / 2 == first["success_rate"]
    assert first["steps"] > 2  # the episodes ran (an episode is at least one step)


def test_shipped_policies_are_small_and_found():
    """Each shipped policy is small enough for the wheel and is found by its env id (that
    each one loads and acts is checked against its claim below)."""
    from touchloc.training.policy import default_policy, shipped_policies

    found = shipped_policies()
    if not found:
        pytest.skip("no shipped policies")
    for path in found:
        assert (path / "model.zip").stat().st_size < 2_000_000, path
        env_id = SB3Policy(path).env_id
        assert default_policy(env_id).is_dir() and path in shipped_policies(env_id)


def _shipped() -> list:
    from touchloc.training.policy import shipped_policies

    return shipped_policies()


def _binom_cdf(k: int, n: int, p: float) -> float:
    """P(X <= k) for X ~ Binomial(n, p)."""
    return sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1))


EPISODES = 2  # per policy, seeds 1000, 1001 (the README's evaluation seeds)
ALPHA = 0.10  # a policy as good as the claim's lower bound fails at most this often


@pytest.mark.slow
@pytest.mark.parametrize("path", _shipped(), ids=lambda p: p.name)
def test_shipped_policy_success_matches_its_claim(path):
    """Each shipped policy on 2 episodes against the success rate its metrics.json claims
    (the final evaluation, 20 episodes: Wilson 95 % interval [lo, hi]): at least the count that
    a policy at ``lo`` would reach with probability 1 - ALPHA, at most the count a policy at
    ``hi`` would exceed with probability ALPHA. The training README's 200-episode figures
    (91.0 / 96.5 / 0.0 % planar, 98.0 % curved, 92.5 % Panda) lie inside these intervals.
    Budget: 2 episodes per policy, 10-12 s each (all five: ~60 s) on the shared 2-core
    machine under a load of 4-5."""
    from touchloc.training.compare import wilson
    from touchloc.training.evaluate import evaluate

    metrics = json.loads((path / "metrics.json").read_text())
    n_eval = int(metrics.get("eval_episodes", 20))
    claim = metrics["final_eval_success_rate"]
    lo, hi = wilson(round(claim * n_eval), n_eval)
    policy = SB3Policy(path)
    res = evaluate(policy.env_id, policy, EPISODES, seed=1000, progress=False,
                   name=policy.name, **policy.env_kwargs)
    assert res["steps"] >= EPISODES  # it acted (the env rejects an action off shape or [-1, 1])
    wins = round(res["success_rate"] * EPISODES)
    k_min = next(k for k in range(EPISODES + 1) if _binom_cdf(k, EPISODES, lo) > ALPHA)
    k_max = next(k for k in range(EPISODES + 1) if 1 - _binom_cdf(k, EPISODES, hi) <= ALPHA)
    assert k_min <= wins <= k_max, (path.name, claim, (lo, hi), res["outcomes"])


def _evaluated() -> list:
    return [p for p in _shipped() if (p / "evaluation.json").is_file()]


REPLAY = 10  # episodes of a shipped policy's quoted evaluation replayed
REPLAY_TOL = 1  # episodes whose outcome may differ (float differences across machines)


def test_every_retreat_task_ships_an_evaluated_policy():
    from touchloc.envs import RETREAT_IDS

    envs = {SB3Policy(p).env_id for p in _evaluated()}
    assert set(RETREAT_IDS) <= envs


@pytest.mark.parametrize("path", _evaluated(), ids=lambda p: p.name)
def test_shipped_policy_reproduces_the_evaluation_the_readme_quotes(path):
    """A shipped policy's ``evaluation.json`` (``touchloc evaluate --json``: 200 held-out
    episodes, each one's outcome) is the figure training/README.md quotes on the policy's row,
    and its first REPLAY episodes, run again here, end the same way (at most REPLAY_TOL
    differ). Budget: about 1 s an episode."""
    from touchloc.training.evaluate import evaluate

    quoted = json.loads((path / "evaluation.json").read_text())
    rate = f"{100 * quoted['success_rate']:.1f} %"
    readme = (Path(__file__).parents[1] / "training" / "README.md").read_text()
    rows = [ln for ln in readme.splitlines() if f"`{path.name}`" in ln and rate in ln]
    assert rows, f"training/README.md quotes no row for {path.name} with {rate}"
    policy = SB3Policy(path)
    res = evaluate(policy.env_id, policy, REPLAY, seed=quoted["seed"], progress=False,
                   name=policy.name, **policy.env_kwargs)
    differ = sum(a != b for a, b in zip(res["outcomes"], quoted["outcomes"][:REPLAY]))
    assert differ <= REPLAY_TOL, (path.name, res["outcomes"], quoted["outcomes"][:REPLAY])


def test_timesteps_round_up_to_whole_rollouts_and_say_so(tmp_path):
    """SB3 learns in whole rollouts (n_steps × n_envs): a request of 100 runs 128, the run
    records both numbers, the log says so, and the progress bar's total is what runs."""
    import yaml

    said = []
    run = train(STAND_IN, "ppo", config=None, timesteps=100, seed=0, out=tmp_path, n_envs=1,
                overrides={"n_steps": 64, "batch_size": 32, "n_epochs": 1}, eval_freq=10_000,
                eval_episodes=1, checkpoint_freq=0, progress=False, log=said.append)
    resolved = yaml.safe_load((run / "config.yaml").read_text())
    assert resolved["n_timesteps_requested"] == 100 and resolved["n_timesteps_run"] == 128
    assert json.loads((run / "metrics.json").read_text())["timesteps"] == 128
    assert len(said) == 1 and "100 timesteps rounded up to 128" in said[0]
    said.clear()
    train(STAND_IN, "ppo", config=None, timesteps=128, seed=0, out=tmp_path / "exact",
          n_envs=1, overrides={"n_steps": 64, "batch_size": 32, "n_epochs": 1},
          eval_freq=10_000, eval_episodes=1, checkpoint_freq=0, progress=False, log=said.append)
    assert said == []
