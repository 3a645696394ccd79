env: touchloc/PlanarArmRecovery-v0
seed: 0
env_kwargs: {}
n_timesteps_run: 300000
algo: ppo
n_envs: 2
n_timesteps: 300000
policy: MlpPolicy
normalize:
  norm_obs: true
  norm_reward: true
n_steps: 1024
batch_size: 256
n_epochs: 10
gamma: 0.99
gae_lambda: 0.95
learning_rate: 0.0001
clip_range: 0.1
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
policy_kwargs: dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), activation_fn=nn.Tanh,
  log_std_init=-1.5)
env_wrapper:
- touchloc.training.residual.ResidualWrapper:
    base: retreat_localized
    scale: 0.5
