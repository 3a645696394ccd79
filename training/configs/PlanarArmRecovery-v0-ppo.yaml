# Residual PPO for touchloc/PlanarArmRecovery-v0: the policy adds a learned correction to the
# retreat_localized planner's action (touchloc.training.residual). rl-baselines3-zoo layout:
#   touchloc train --env touchloc/PlanarArmRecovery-v0 --algo ppo
#   python -m rl_zoo3.train --algo ppo --env touchloc/PlanarArmRecovery-v0 --gym-packages touchloc.envs -conf training/configs/PlanarArmRecovery-v0-ppo.yaml
touchloc/PlanarArmRecovery-v0:
  env_wrapper:
    - touchloc.training.residual.ResidualWrapper:
        base: retreat_localized
        scale: 0.5
  n_envs: 2
  n_timesteps: 300000
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 1.0e-4
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), activation_fn=nn.Tanh, log_std_init=-1.5)"
