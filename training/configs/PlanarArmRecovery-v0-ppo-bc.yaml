# PPO for touchloc/PlanarArmRecovery-v0, rl-baselines3-zoo layout: usable as
#   touchloc train --env touchloc/PlanarArmRecovery-v0 --config training/configs/PlanarArmRecovery-v0-ppo-bc.yaml
#   python -m rl_zoo3.train --algo ppo --env touchloc/PlanarArmRecovery-v0 --gym-packages touchloc.envs -conf training/configs/PlanarArmRecovery-v0-ppo-bc.yaml
touchloc/PlanarArmRecovery-v0:
  n_envs: 2
  n_timesteps: 200000
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 512
  batch_size: 128
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), activation_fn=nn.Tanh, log_std_init=0.0)"
# Behaviour cloning before PPO (touchloc only; rl_zoo3 reads just the section above and ignores
# this one). --no-imitation trains from scratch, --imitation-teacher NAME swaps the teacher.
imitation:
  # a privileged teacher: the planner on the oracle contact (a lockstep shadow env), while the
  # student learns from its own observations (the estimate, by default)
  teacher: retreat_oracle
  teacher_localization: oracle
  episodes: 200
  epochs: 30
  dagger_rounds: 3
  dagger_episodes: 40
  dagger_beta: 0.5
  value_epochs: 10
  log_std_init_after: -1.5
  eval_episodes: 20
  finetune:
    learning_rate: 1.0e-4
    clip_range: 0.1
