env: touchloc/PandaRetreat-v1
seed: 0
env_kwargs:
  localization: estimate
n_timesteps_requested: 30000
n_timesteps_run: 30720
algo: ppo
n_timesteps: 100000
policy: MlpPolicy
normalize:
  norm_obs: true
  norm_reward: true
n_envs: 1
reset_ahead: false
