# rl-zoo3 format. Read by python -m training.train and python -m rl_zoo3.train --conf-file.
pin_env/Pinning-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  n_steps: 64
  batch_size: 128
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.0
  gae_lambda: 1.0
  ent_coef: 0.01
  env_kwargs:
    pool_size: 1024
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]))"

pin_env/PinningBudget-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  n_steps: 64
  batch_size: 128
  gamma: 1.0
  ent_coef: 0.01

pin_env/PinningContinuous-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  n_steps: 64
  batch_size: 128
  gamma: 0.0
  env_kwargs:
    gain_levels: 33
