pin_env/Pinning-v0:
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  learning_starts: 1000
  buffer_size: 50000
  batch_size: 64
  gamma: 0.0
  train_freq: 1
  target_update_interval: 500
  exploration_fraction: 0.3
  env_kwargs:
    pool_size: 1024
    action_format: discrete
