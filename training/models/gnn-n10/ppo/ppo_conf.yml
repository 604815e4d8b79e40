pin_env/Pinning-v0:
  n_envs: 8
  policy: GraphActorCriticPolicy
  n_steps: 32
  batch_size: 256
  n_epochs: 2
  learning_rate: 5.0e-05
  clip_range: 0.1
  gamma: 0.0
  gae_lambda: 1.0
  ent_coef: 0.0
  env_kwargs:
    action_format: discrete
    observation_format: dict
    reward: regret
    pool_size: 8192
    scenario:
      family: erdos_renyi
      num_nodes: 10
      num_topologies: 4
      edge_prob: 0.3
      directed: true
      period:
        uniform:
        - 0.5
        - 8.0
      gains:
      - 1.0
      - 5.0
      - 10.0
  policy_kwargs: dict(pretrained='outputs/runs/gnn-n10-pre/model.pt', budget=False)
