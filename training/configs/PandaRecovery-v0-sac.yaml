# SAC for touchloc/PandaRecovery-v0, rl-baselines3-zoo layout: usable as
#   touchloc train --env touchloc/PandaRecovery-v0 --algo sac
#   python -m rl_zoo3.train --algo sac --env touchloc/PandaRecovery-v0 --gym-packages touchloc.envs -conf training/configs/PandaRecovery-v0-sac.yaml
touchloc/PandaRecovery-v0:
  n_envs: 2
  n_timesteps: 120000
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: 3.0e-4
  buffer_size: 200000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.99
  tau: 0.01
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[256, 256])"
