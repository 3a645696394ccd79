# PPO from scratch on touchloc/PandaRetreat-v1 (no planner in the loop): the retreat task's
# recipe, the same on every arm. Short episodes (at most 75 steps), so short rollouts.
#   touchloc train --env touchloc/PandaRetreat-v1 --algo ppo [--localization none|oracle]
touchloc/PandaRetreat-v1:
  n_timesteps: 30000
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 256
  batch_size: 64
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh, log_std_init=-1.0)"
