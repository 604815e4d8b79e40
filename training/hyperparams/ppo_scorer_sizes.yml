# The node-scoring policy trained on N in [6, 20] (padded to 20 nodes; padding is masked inside the
# policy), for evaluation at any N (pin_env.agents.scorer.NodeScoringAgent).
pin_env/Pinning-v0:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'NodeScoringPolicy'
  n_steps: 64
  batch_size: 512
  n_epochs: 4
  learning_rate: !!float 1e-3
  gamma: 0.0
  gae_lambda: 1.0
  ent_coef: 0.003
  env_kwargs:
    action_format: discrete
    reward: regret
    pool_size: 4096
    scenario:
      family: erdos_renyi
      num_nodes: [6, 20]
      num_topologies: 4
      edge_prob: 0.3
      directed: true
      period: {uniform: [0.5, 8.0]}
      gains: [1.0, 5.0, 10.0]
  policy_kwargs: "dict(num_topologies=4, state_dim=2, num_gains=3, hidden=64)"
