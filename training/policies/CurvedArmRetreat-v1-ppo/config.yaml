env: touchloc/CurvedArmRetreat-v1
seed: 0
env_kwargs:
  localization: estimate
n_timesteps_requested: 30000
n_timesteps_run: 30208
algo: ppo
n_timesteps: 30000
policy: MlpPolicy
normalize:
  norm_obs: true
  norm_reward: true
n_steps: 256
batch_size: 64
n_epochs: 10
gamma: 0.98
gae_lambda: 0.95
learning_rate: 0.0003
clip_range: 0.2
ent_coef: 0.0
policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh,
  log_std_init=-1.0)
n_envs: 1
reset_ahead: false
