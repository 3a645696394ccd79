# SAC from scratch on touchloc/PandaRetreat-v1, beside the PPO recipe (same budget).
#   touchloc train --env touchloc/PandaRetreat-v1 --algo sac
touchloc/PandaRetreat-v1:
  n_timesteps: 30000
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: 3.0e-4
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.98
  tau: 0.01
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[128, 128])"
