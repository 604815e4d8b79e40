pin_env/Pinning-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  n_steps: 8
  gamma: 0.0
  ent_coef: 0.01
  env_kwargs:
    pool_size: 1024
