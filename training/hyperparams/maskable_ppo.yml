# Same format; only python -m training.train reads it (rl-zoo3 has no MaskablePPO).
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

pin_env/PinningBudget-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  n_steps: 64
  batch_size: 128
  gamma: 1.0
