# The node-scoring policy (pin_env/policies/scorer.py): one shared MLP scores every (node, gain).
# Read by python -m training.train --conf-file training/hyperparams/ppo_scorer.yml.
pin_env/Pinning-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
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
    pool_size: 8192
    scenario:
      family: erdos_renyi
      num_nodes: 10
      num_topologies: 4
      edge_prob: 0.3
      directed: true
      period: {uniform: [0.5, 8.0]}
      gains: [1.0, 5.0, 10.0]
  policy_kwargs: "dict(num_topologies=4, state_dim=2, num_gains=3, hidden=64)"

# k = 2 controllers picked one per step (fallback for the multi-agent env), gain w = 10.
pin_env/PinningBudget-v0:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'NodeScoringPolicy'
  n_steps: 64
  batch_size: 512
  n_epochs: 4
  learning_rate: !!float 1e-3
  gamma: 1.0
  gae_lambda: 1.0
  ent_coef: 0.003
  env_kwargs:
    k: 2
    gain: 10.0
    reward: regret
    pool_size: 1024
    scenario:
      family: erdos_renyi
      num_nodes: 10
      num_topologies: 4
      edge_prob: 0.3
      directed: true
      period: {uniform: [0.5, 8.0]}
      gains: [1.0, 5.0, 10.0]
  policy_kwargs: "dict(num_topologies=4, state_dim=2, num_gains=1, budget=True, hidden=32)"
